//! A deployment's keys for mutual TLS between hosts (DESIGN.md §9): its own
//! certificate authority, and a key and certificate per host issued by it.
//!
//! `twinlayer keys init DIR` makes the authority (`DIR/ca.pem`, and its
//! private key `DIR/ca.key`, which never leaves that machine);
//! `twinlayer keys issue NAME --dir DIR` makes `DIR/NAME/`, the folder that
//! host NAME is given: the authority's certificate (`ca.pem`), its own
//! certificate (`cert.pem`) and its private key (`key.pem`). A daemon and an
//! orchestrator are handed such a folder (`--keys DIR/NAME`) and then
//! accept only peers that present a certificate of the same authority, and
//! connect only to peers that prove the name or address they are dialled by
//! (the certificate's subject alternative names).
//!
//! Every folder made here is owner-only (0700) and every file 0600, created
//! new and without following links; a folder handed to `--keys` whose
//! private key another user may read (or that is not this user's) is
//! refused, as OpenSSH refuses such keys.

use std::os::unix::fs::{DirBuilderExt as _, MetadataExt as _};
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
};

/// The authority's certificate, in the authority's folder and in every
/// host's.
pub const CA_CERT: &str = "ca.pem";
/// The authority's private key (only in the authority's folder).
pub const CA_KEY: &str = "ca.key";
/// A host's certificate.
pub const CERT: &str = "cert.pem";
/// A host's private key.
pub const KEY: &str = "key.pem";

/// How long the authority's certificate is valid, in days (ten years).
pub const CA_DAYS: u32 = 3650;
/// How long a host's certificate is valid by default, in days.
pub const HOST_DAYS: u32 = 825;

/// Why keys cannot be made or used.
#[derive(Debug, thiserror::Error)]
pub enum KeysError {
    /// A file or folder could not be read, made or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// The folder already holds what would be made.
    #[error("{0} exists already: keys are never overwritten (remove it first to make new ones)")]
    Exists(PathBuf),
    /// The folder handed to `--keys` lacks a file.
    #[error(
        "{dir} has no {file}: it is not a host's keys folder (make one with `twinlayer keys issue NAME --dir CA_DIR`)"
    )]
    Missing {
        /// The folder.
        dir: PathBuf,
        /// The file it lacks.
        file: &'static str,
    },
    /// A private key another user could read or replace.
    #[error("{path}: {why}; a private key must be this user's and readable by no one else (chmod 600 {path})")]
    Unprotected {
        /// The key file.
        path: PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// A host name that cannot be a folder name or a certificate's name.
    #[error("`{0}` is not a host name: use letters, digits, `-`, `_` and `.` (not `ca`)")]
    Name(String),
    /// The certificate could not be made (an address that is no IP address
    /// or DNS name, a damaged authority file).
    #[error("{0}")]
    Certificate(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> KeysError + '_ {
    move |source| KeysError::Io { path: path.to_owned(), source }
}

fn cert_error(e: rcgen::Error) -> KeysError {
    KeysError::Certificate(e.to_string())
}

/// A host's keys folder, checked: what a TLS session presents and trusts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    dir: PathBuf,
}

impl Keys {
    /// The keys in `dir` (made by [`issue`]): its three files must exist,
    /// and its private key be this user's and readable by no one else.
    pub fn open(dir: &Path) -> Result<Self, KeysError> {
        for file in [CA_CERT, CERT, KEY] {
            if !dir.join(file).is_file() {
                return Err(KeysError::Missing { dir: dir.to_owned(), file });
            }
        }
        let key = dir.join(KEY);
        let meta = std::fs::symlink_metadata(&key).map_err(io(&key))?;
        let unprotected = |why: String| KeysError::Unprotected { path: key.clone(), why };
        if meta.file_type().is_symlink() {
            return Err(unprotected("it is a symbolic link".to_owned()));
        }
        let me = std::fs::metadata("/proc/self").map_err(io(Path::new("/proc/self")))?.uid();
        if meta.uid() != me {
            return Err(unprotected(format!("it belongs to uid {}, not to this user (uid {me})", meta.uid())));
        }
        if meta.mode() & 0o077 != 0 {
            return Err(unprotected(format!("its mode is {:03o}", meta.mode() & 0o777)));
        }
        let dir = std::fs::canonicalize(dir).map_err(io(dir))?;
        Ok(Self { dir })
    }

    /// The authority's certificate: whom to trust.
    pub fn ca(&self) -> PathBuf {
        self.dir.join(CA_CERT)
    }

    /// This host's certificate.
    pub fn cert(&self) -> PathBuf {
        self.dir.join(CERT)
    }

    /// This host's private key.
    pub fn key(&self) -> PathBuf {
        self.dir.join(KEY)
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

/// Makes `dir` owner-only, creating it (and its parents) if missing.
fn private_dir(dir: &Path) -> Result<(), KeysError> {
    use std::os::unix::fs::PermissionsExt as _;
    std::fs::DirBuilder::new().recursive(true).mode(0o700).create(dir).map_err(io(dir))?;
    let meta = std::fs::symlink_metadata(dir).map_err(io(dir))?;
    if meta.file_type().is_symlink() {
        return Err(KeysError::Io { path: dir.to_owned(), source: std::io::Error::other("a symbolic link") });
    }
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700)).map_err(io(dir))
}

fn write_new(path: &Path, text: &str) -> Result<(), KeysError> {
    twinlayer_ipc::private::write_private(path, text).map_err(|e| match e.kind() {
        std::io::ErrorKind::AlreadyExists => KeysError::Exists(path.to_owned()),
        _ => KeysError::Io { path: path.to_owned(), source: e },
    })
}

/// From a day ago (clocks of hosts differ) to `days` from now.
fn validity(params: &mut CertificateParams, days: u32) {
    let now = time::OffsetDateTime::now_utc();
    params.not_before = now - time::Duration::days(1);
    params.not_after = now + time::Duration::days(i64::from(days));
}

/// The authority's name and powers: what its certificate says, and what a
/// certificate it issues names as its issuer (with the key identifier of
/// its key), so that issuing needs its key and not its certificate parsed.
fn ca_params() -> Result<CertificateParams, KeysError> {
    let mut params = CertificateParams::new(Vec::new()).map_err(cert_error)?;
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.distinguished_name.push(DnType::CommonName, "twinlayer deployment CA");
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    Ok(params)
}

/// Makes a deployment's certificate authority in `dir` (made owner-only if
/// missing): `ca.pem` and `ca.key`. An authority already there is kept and
/// this is an error.
pub fn init(dir: &Path) -> Result<(), KeysError> {
    for file in [CA_CERT, CA_KEY] {
        if dir.join(file).exists() {
            return Err(KeysError::Exists(dir.join(file)));
        }
    }
    private_dir(dir)?;
    let mut params = ca_params()?;
    validity(&mut params, CA_DAYS);
    let key = KeyPair::generate().map_err(cert_error)?;
    let cert = params.self_signed(&key).map_err(cert_error)?;
    // The key first: a folder with a certificate but no key is useless.
    write_new(&dir.join(CA_KEY), &key.serialize_pem())?;
    write_new(&dir.join(CA_CERT), &cert.pem())
}

/// Whether `name` may name a host's keys folder and certificate.
fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name != "ca"
        && !name.starts_with('.')
        && name.len() <= 253
        && name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

/// Whether `s` is a DNS name: dot-separated labels of letters, digits and
/// inner hyphens, 63 characters each at most.
fn dns_name(s: &str) -> bool {
    s.len() <= 253
        && s.split('.').all(|l| {
            (1..=63).contains(&l.len())
                && l.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
                && !l.starts_with('-')
                && !l.ends_with('-')
        })
}

/// Issues host `name` a key and certificate from the authority in `ca_dir`,
/// valid for `days`, for the names and addresses `addresses` (IP addresses
/// or DNS names the host is dialled by) and for `name` itself: the folder
/// `ca_dir/name` with `ca.pem`, `cert.pem` and `key.pem`. Its path.
pub fn issue(ca_dir: &Path, name: &str, addresses: &[String], days: u32) -> Result<PathBuf, KeysError> {
    if !valid_name(name) {
        return Err(KeysError::Name(name.to_owned()));
    }
    let read = |file: &str| {
        let path = ca_dir.join(file);
        std::fs::read_to_string(&path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => KeysError::Missing { dir: ca_dir.to_owned(), file: CA_KEY },
            _ => KeysError::Io { path, source: e },
        })
    };
    let (ca_key, ca_cert) = (read(CA_KEY)?, read(CA_CERT)?);
    let signer = KeyPair::from_pem(&ca_key).map_err(cert_error)?;
    let issuer = Issuer::new(ca_params()?, signer);
    let out = ca_dir.join(name);
    if out.exists() {
        return Err(KeysError::Exists(out));
    }
    if let Some(bad) = addresses.iter().find(|a| a.parse::<std::net::IpAddr>().is_err() && !dns_name(a)) {
        return Err(KeysError::Certificate(format!("`{bad}` is neither an IP address nor a DNS name")));
    }
    let mut sans = vec![name.to_owned()];
    sans.extend(addresses.iter().filter(|a| a.as_str() != name).cloned());
    let mut params = CertificateParams::new(sans).map_err(cert_error)?;
    params.distinguished_name.push(DnType::CommonName, name);
    params.use_authority_key_identifier_extension = true;
    params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    // Every host both listens (a daemon, the orchestrator's router) and connects.
    params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
    validity(&mut params, days);
    let key = KeyPair::generate().map_err(cert_error)?;
    let cert = params.signed_by(&key, &issuer).map_err(cert_error)?;
    std::fs::DirBuilder::new().mode(0o700).create(&out).map_err(|e| match e.kind() {
        std::io::ErrorKind::AlreadyExists => KeysError::Exists(out.clone()),
        _ => KeysError::Io { path: out.clone(), source: e },
    })?;
    write_new(&out.join(KEY), &key.serialize_pem())?;
    write_new(&out.join(CERT), &cert.pem())?;
    write_new(&out.join(CA_CERT), &ca_cert)?;
    Ok(out)
}

/// Keys for one process's own use, removed when dropped: an authority and
/// a host `local` valid for loopback (`127.0.0.1`, `::1`, `localhost`),
/// in a new owner-only folder. For measuring TLS on one host (`bench`) and
/// for tests of it.
#[derive(Debug)]
pub struct Ephemeral {
    dir: PathBuf,
    keys: Keys,
}

impl Ephemeral {
    /// New keys in a new folder under `under` (which must exist).
    pub fn new(under: &Path) -> Result<Self, KeysError> {
        use std::sync::atomic::{AtomicU32, Ordering};
        static MADE: AtomicU32 = AtomicU32::new(0);
        let n = MADE.fetch_add(1, Ordering::Relaxed);
        let dir = under.join(format!("keys-{}-{n}", std::process::id()));
        std::fs::DirBuilder::new().mode(0o700).create(&dir).map_err(io(&dir))?;
        // Removed from here on, also when what follows fails.
        let mut made = Self { dir, keys: Keys { dir: PathBuf::new() } };
        init(&made.dir)?;
        let loopback = ["127.0.0.1", "::1", "localhost"].map(str::to_owned);
        let host = issue(&made.dir, "local", &loopback, 1)?;
        made.keys = Keys::open(&host)?;
        Ok(made)
    }

    /// The host's keys.
    pub fn keys(&self) -> &Keys {
        &self.keys
    }
}

impl Drop for Ephemeral {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt as _;

    /// Guards what `keys init` and `keys issue` leave: owner-only folders
    /// and files, a host folder that `Keys::open` accepts, and nothing
    /// overwritten by a second init or issue.
    #[test]
    fn made_keys_are_private_and_never_overwritten() {
        let tmp = tempfile::tempdir().unwrap();
        let ca = tmp.path().join("ca");
        init(&ca).unwrap();
        let host = issue(&ca, "edge", &["10.77.0.2".to_owned(), "edge.lab".to_owned()], 30).unwrap();
        for (path, mode) in [
            (ca.clone(), 0o700),
            (ca.join(CA_KEY), 0o600),
            (ca.join(CA_CERT), 0o600),
            (host.clone(), 0o700),
            (host.join(KEY), 0o600),
            (host.join(CERT), 0o600),
        ] {
            assert_eq!(std::fs::metadata(&path).unwrap().mode() & 0o777, mode, "{}", path.display());
        }
        let keys = Keys::open(&host).unwrap();
        assert_eq!(std::fs::read_to_string(keys.ca()).unwrap(), std::fs::read_to_string(ca.join(CA_CERT)).unwrap());
        assert!(matches!(init(&ca), Err(KeysError::Exists(_))));
        assert!(matches!(issue(&ca, "edge", &[], 30), Err(KeysError::Exists(_))));
        assert!(matches!(issue(&ca, "../up", &[], 30), Err(KeysError::Name(_))));
        assert!(matches!(issue(&ca, "bad", &["not an address".to_owned()], 30), Err(KeysError::Certificate(_))));
    }

    /// Guards the refusal of a private key others may read (as OpenSSH
    /// refuses one), and of a folder that is not a host's.
    #[test]
    fn a_readable_private_key_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let ca = tmp.path().join("ca");
        init(&ca).unwrap();
        let host = issue(&ca, "main", &[], 30).unwrap();
        std::fs::set_permissions(host.join(KEY), std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = Keys::open(&host).unwrap_err();
        assert!(matches!(e, KeysError::Unprotected { .. }), "{e}");
        assert!(e.to_string().contains("mode is 644"), "{e}");
        assert!(matches!(Keys::open(&ca), Err(KeysError::Missing { file: CERT, .. })));
    }
}
