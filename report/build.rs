//! Records the git revision the binary was built from, and the versions of
//! the crates that shape a run's numbers and files, for `summary.json`.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

fn main() {
    let revision = match git(&["rev-parse", "HEAD"]) {
        Some(rev) if !rev.is_empty() => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
            if dirty { format!("{rev}-dirty") } else { rev }
        }
        _ => "unknown".to_owned(),
    };
    println!("cargo:rustc-env=TWINLAYER_GIT_REVISION={revision}");
    // The crates that matter, at the versions Cargo.lock pins.
    const CRATES: [&str; 8] = ["iceoryx2", "zenoh", "postcard", "serde", "toml", "plotters", "tokio", "clap"];
    let lock_path =
        std::path::Path::new(&std::env::var("CARGO_MANIFEST_DIR").unwrap_or_default()).join("../Cargo.lock");
    println!("cargo:rerun-if-changed={}", lock_path.display());
    let lock = std::fs::read_to_string(&lock_path).unwrap_or_default();
    let mut versions = Vec::new();
    for block in lock.split("[[package]]") {
        let field =
            |key: &str| block.lines().find_map(|l| l.strip_prefix(key).map(|v| v.trim().trim_matches('"').to_owned()));
        if let (Some(name), Some(version)) = (field("name = "), field("version = "))
            && CRATES.contains(&name.as_str())
        {
            versions.push(format!("{name}={version}"));
        }
    }
    println!("cargo:rustc-env=TWINLAYER_CRATES={}", versions.join(";"));
    if let Some(dir) = git(&["rev-parse", "--git-dir"]) {
        println!("cargo:rerun-if-changed={dir}/HEAD");
        println!("cargo:rerun-if-changed={dir}/index");
    }
}
