//! `stillwater`: see `stillwater --help`.

use clap::Parser;

mod cli;
mod operate;
mod progress;
mod replay;

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("STILLWATER_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(launch_supervisor::logfile::Tee)
        .init();
    let cli = cli::Cli::parse();
    match cli::main_with(cli) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("stillwater: error: {e:#}");
            std::process::exit(1);
        }
    }
}
