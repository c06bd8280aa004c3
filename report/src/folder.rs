//! A folder the program writes into (a run folder, a sweep's, a comparison's,
//! `plot --out`), safe against other local users: the one place where a file
//! of twinlayer's output is created.
//!
//! A [`Folder`] is opened once, by its path, without following a link
//! there, and refused unless it belongs to this user and no other user may
//! write in it (group or others): then nobody else can plant a link, move a
//! file or add one in it while it is written. Every file in it is then made
//! relative to the folder's descriptor (`openat`), never through a link
//! (`O_NOFOLLOW`), a new one with `O_EXCL`, so no write lands outside the
//! folder even if a link is there already (the user's own, or one left from
//! before the folder was refused). A file written whole or not at all
//! ([`Folder::write`]) goes to a temporary name of its own, is synced, then
//! renamed over its name — which replaces a link rather than following it.

use std::ffi::{OsStr, OsString};
use std::fs::File;
use std::io::Write as _;
use std::os::fd::OwnedFd;
use std::os::unix::ffi::OsStrExt as _;
use std::path::{Path, PathBuf};

use rustix::fs::{AtFlags, Mode, OFlags};
use rustix::io::Errno;

use crate::ReportError;

/// The mode of a file made here (less by the umask): no other user may write it.
const FILE_MODE: u32 = 0o644;
/// The mode of a folder made here (less by the umask).
const DIR_MODE: u32 = 0o755;

/// A folder of this user's, open, whose files are made relative to it.
#[derive(Debug)]
pub struct Folder {
    fd: OwnedFd,
    path: PathBuf,
    made: bool,
}

impl Folder {
    /// Opens the folder `path`, which must exist, be a folder (not a link to
    /// one), belong to this user and be writable by no one else.
    pub fn open(path: &Path) -> Result<Self, ReportError> {
        let flags = OFlags::RDONLY | OFlags::DIRECTORY | OFlags::NOFOLLOW | OFlags::CLOEXEC;
        let fd = rustix::fs::open(path, flags, Mode::empty()).map_err(|e| match e {
            Errno::LOOP | Errno::NOTDIR if is_link(path) => ReportError::Refused(format!(
                "{} is a symbolic link: name the folder itself (a link could point anywhere)",
                path.display()
            )),
            Errno::NOTDIR => ReportError::Refused(format!("{} is a file, not a folder", path.display())),
            e => ReportError::Io { what: "open folder", path: path.to_path_buf(), source: e.into() },
        })?;
        let st = rustix::fs::fstat(&fd).map_err(|e| ReportError::Io {
            what: "inspect folder",
            path: path.to_path_buf(),
            source: e.into(),
        })?;
        let me = rustix::process::geteuid().as_raw();
        if st.st_uid != me {
            return Err(ReportError::Refused(format!(
                "{} belongs to uid {}, not to this user (uid {me}): its owner could make what is written there \
                 land anywhere; choose a folder of your own",
                path.display(),
                st.st_uid
            )));
        }
        let mode = st.st_mode & 0o7777;
        if mode & 0o022 != 0 {
            return Err(ReportError::Refused(format!(
                "{} can be written by other users (mode {mode:o}): they could replace what is written there; \
                 `chmod go-w {}`, or choose another folder",
                path.display(),
                path.display()
            )));
        }
        Ok(Self { fd, path: path.to_path_buf(), made: false })
    }

    /// Opens the folder `path` as [`Folder::open`], making it (and its
    /// parents) first when it does not exist.
    pub fn create(path: &Path) -> Result<Self, ReportError> {
        let io = |source: std::io::Error| ReportError::Io { what: "create folder", path: path.to_path_buf(), source };
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(io)?;
        }
        let made = match rustix::fs::mkdir(path, Mode::from_raw_mode(DIR_MODE)) {
            Ok(()) => true,
            Err(Errno::EXIST) => false,
            Err(e) => return Err(io(e.into())),
        };
        Ok(Self { made, ..Self::open(path)? })
    }

    /// The folder's path, as it was named.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether [`Folder::create`] made it (it did not exist).
    pub fn was_made(&self) -> bool {
        self.made
    }

    /// The names in the folder.
    pub fn names(&self) -> Result<Vec<OsString>, ReportError> {
        let io = |e: Errno| ReportError::Io { what: "list", path: self.path.clone(), source: e.into() };
        let mut names = Vec::new();
        for entry in rustix::fs::Dir::read_from(&self.fd).map_err(io)? {
            let name = entry.map_err(io)?.file_name().to_bytes().to_vec();
            if name != b"." && name != b".." {
                names.push(OsStr::from_bytes(&name).to_owned());
            }
        }
        Ok(names)
    }

    /// Makes file `name`, which must not exist (not even as a link), for writing.
    pub fn create_new(&self, name: &str) -> std::io::Result<File> {
        self.open_new(name, OFlags::empty())
    }

    /// Makes file `name` afresh for appending: whatever had that name (a
    /// file, a link) is removed first, not followed.
    pub fn replace(&self, name: &str) -> std::io::Result<File> {
        self.remove(name)?;
        self.open_new(name, OFlags::APPEND)
    }

    fn open_new(&self, name: &str, extra: OFlags) -> std::io::Result<File> {
        let flags = OFlags::WRONLY | OFlags::CREATE | OFlags::EXCL | OFlags::NOFOLLOW | OFlags::CLOEXEC | extra;
        Ok(File::from(rustix::fs::openat(&self.fd, name, flags, Mode::from_raw_mode(FILE_MODE))?))
    }

    /// Writes `name` whole or not at all: into a new temporary file beside
    /// it (`.NAME.XXXXXX.tmp`), synced to disk, then renamed over `name`. On
    /// an error nothing of it is left, and what `name` was is unchanged.
    pub fn write(&self, name: &str, contents: &[u8]) -> Result<(), ReportError> {
        let (tmp, file) = self.temporary(name).map_err(|source| self.error("write", name, source))?;
        let written = (|| {
            let mut file = file;
            file.write_all(contents)?;
            file.sync_all()?;
            rustix::fs::renameat(&self.fd, &tmp, &self.fd, name)?;
            Ok(())
        })();
        written.map_err(|source| {
            let _ = rustix::fs::unlinkat(&self.fd, &tmp, AtFlags::empty());
            self.error("write", name, source)
        })
    }

    /// A new temporary file for `name`, under a name no one else chose.
    fn temporary(&self, name: &str) -> std::io::Result<(String, File)> {
        loop {
            let tag: String = (0..6).map(|_| fastrand::alphanumeric()).collect();
            let tmp = format!(".{name}.{tag}.tmp");
            match self.create_new(&tmp) {
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                made => return made.map(|f| (tmp, f)),
            }
        }
    }

    /// Removes `name` (the link itself when it is one); whether it was there.
    pub fn remove(&self, name: impl AsRef<OsStr>) -> std::io::Result<bool> {
        match rustix::fs::unlinkat(&self.fd, name.as_ref(), AtFlags::empty()) {
            Ok(()) => Ok(true),
            Err(Errno::NOENT) => Ok(false),
            Err(e) => Err(e.into()),
        }
    }

    /// Whether `name` is here as something other than a folder (a file, a
    /// link: what [`Folder::remove`] can remove).
    pub fn has_file(&self, name: impl AsRef<OsStr>) -> bool {
        rustix::fs::statat(&self.fd, name.as_ref(), AtFlags::SYMLINK_NOFOLLOW)
            .is_ok_and(|st| rustix::fs::FileType::from_raw_mode(st.st_mode) != rustix::fs::FileType::Directory)
    }

    /// Syncs file `name` to disk, if it is there (a regular file, not a link).
    pub fn sync_file(&self, name: &str) -> Result<(), ReportError> {
        let flags = OFlags::RDONLY | OFlags::NOFOLLOW | OFlags::CLOEXEC;
        match rustix::fs::openat(&self.fd, name, flags, Mode::empty()).and_then(rustix::fs::fsync) {
            Ok(()) | Err(Errno::NOENT) => Ok(()),
            Err(e) => Err(self.error("sync", name, e.into())),
        }
    }

    /// Syncs the folder itself (its names) to disk.
    pub fn sync(&self) -> Result<(), ReportError> {
        rustix::fs::fsync(&self.fd).map_err(|e| ReportError::Io {
            what: "sync",
            path: self.path.clone(),
            source: e.into(),
        })
    }

    /// An error doing `what` to file `name` here.
    pub fn error(&self, what: &'static str, name: &str, source: std::io::Error) -> ReportError {
        ReportError::Io { what, path: self.path.join(name), source }
    }
}

/// Whether `path` itself is a symbolic link.
fn is_link(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Guards that no write follows a link: a link planted under the name
    /// written, and under every temporary name's pattern, is replaced, not
    /// written through; the file it points to is unchanged.
    #[test]
    fn writes_replace_links_and_never_follow_them() {
        let t = tempfile::tempdir().unwrap();
        let victim = t.path().join("victim");
        std::fs::write(&victim, "theirs").unwrap();
        let dir = t.path().join("d");
        std::fs::create_dir(&dir).unwrap();
        for name in ["a.txt", "b.txt", ".a.txt.tmp"] {
            std::os::unix::fs::symlink(&victim, dir.join(name)).unwrap();
        }
        let f = Folder::open(&dir).unwrap();
        f.write("a.txt", b"mine").unwrap();
        f.replace("b.txt").unwrap().write_all(b"mine too").unwrap();
        assert!(f.create_new(".a.txt.tmp").is_err(), "a new file opened through a link");
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "theirs");
        assert_eq!(std::fs::read_to_string(dir.join("a.txt")).unwrap(), "mine");
        assert!(!std::fs::symlink_metadata(dir.join("b.txt")).unwrap().file_type().is_symlink());
        assert!(f.names().unwrap().iter().all(|n| !n.to_string_lossy().ends_with(".tmp") || n == ".a.txt.tmp"));
    }

    /// Guards the folder's own checks: a link to a folder, a file, and a
    /// folder others may write in are each refused with the reason.
    #[test]
    fn unsafe_folders_are_refused_with_the_reason() {
        use std::os::unix::fs::PermissionsExt as _;
        let t = tempfile::tempdir().unwrap();
        let open = t.path().join("open");
        std::fs::create_dir(&open).unwrap();
        std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o777)).unwrap();
        std::os::unix::fs::symlink(t.path(), t.path().join("link")).unwrap();
        std::fs::write(t.path().join("file"), "").unwrap();
        for (name, says) in [
            ("open", "can be written by other users (mode 777)"),
            ("link", "is a symbolic link"),
            ("file", "is a file, not a folder"),
        ] {
            let e = Folder::create(&t.path().join(name)).unwrap_err();
            assert!(matches!(e, ReportError::Refused(_)) && e.to_string().contains(says), "{name}: {e}");
        }
        let made = Folder::create(&t.path().join("new/deeper")).unwrap();
        assert!(made.was_made() && made.names().unwrap().is_empty());
        assert!(!Folder::create(&t.path().join("new/deeper")).unwrap().was_made());
    }
}
