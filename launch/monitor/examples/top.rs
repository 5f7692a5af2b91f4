//! `stillwater top` before it is wired into the `stillwater` binary:
//! `cargo run --release -p launch-monitor --example top -- [--run DIR] [--once [--json]]`.

use clap::Parser;

/// stillwater top: a live monitor of a running stack.
#[derive(Debug, Parser)]
struct Cli {
    #[command(flatten)]
    top: launch_monitor::TopArgs,
}

fn main() {
    let cli = Cli::parse();
    match launch_monitor::cmd_top(&cli.top) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("stillwater: top: error: {e:#}");
            std::process::exit(1);
        }
    }
}
