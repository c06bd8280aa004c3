//! Nothing but dependencies: this crate makes every build of the workspace
//! use one feature set for the crates its tests share with its programs, so
//! that the test build reuses the release build's artifacts (its
//! Cargo.toml says which and why).
