//! Hands this build's compiler flags and release-profile overrides to the
//! crate (`build::Build` in report.json and bench.json): the workspace's
//! binaries are built in one invocation, so they are the stack's and the
//! baselines' as well.

/// The release profile's settings that `CARGO_PROFILE_RELEASE_*` can
/// override from the environment and that change the code (what
/// `scripts/pgo-build` sets).
const PROFILE_KEYS: [&str; 3] = ["LTO", "CODEGEN_UNITS", "OPT_LEVEL"];

fn main() {
    println!("cargo:rerun-if-env-changed=CARGO_ENCODED_RUSTFLAGS");
    let flags = std::env::var("CARGO_ENCODED_RUSTFLAGS").unwrap_or_default();
    // one flag per 0x1f, as cargo passes them
    println!("cargo:rustc-env=STILLWATER_BUILD_RUSTFLAGS={flags}");
    let mut overrides = Vec::new();
    for key in PROFILE_KEYS {
        let var = format!("CARGO_PROFILE_RELEASE_{key}");
        println!("cargo:rerun-if-env-changed={var}");
        if let Ok(value) = std::env::var(&var) {
            overrides.push(format!("{}={value}", key.to_lowercase()));
        }
    }
    println!(
        "cargo:rustc-env=STILLWATER_BUILD_PROFILE_OVERRIDES={}",
        overrides.join("\u{1f}")
    );
}
