//! Files only their owner may read: written once, whole, never through a link.

use std::io::Write as _;
use std::os::unix::fs::OpenOptionsExt as _;
use std::path::Path;

/// Writes `text` to a new file `path`, mode 0600, never through a link nor
/// over an existing file, and syncs it (the runs' folder's secret here,
/// a deployment's keys in `twinlayer-net`).
pub fn write_private(path: &Path, text: &str) -> std::io::Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)?;
    f.write_all(text.as_bytes())?;
    f.sync_all()
}
