//! Hands the compiler flags of this build to the crate (`build::Build` in
//! bench.json): the workspace's binaries are built in one invocation, so
//! they are the flags of the stack and of the baselines as well.

fn main() {
    println!("cargo:rerun-if-env-changed=CARGO_ENCODED_RUSTFLAGS");
    let flags = std::env::var("CARGO_ENCODED_RUSTFLAGS").unwrap_or_default();
    // one flag per 0x1f, as cargo passes them
    println!("cargo:rustc-env=STILLWATER_BUILD_RUSTFLAGS={flags}");
}
