//! The `leafhil` binary: parses the command line and hands it to [`cli`]; errors print as one
//! line (with their causes) and exit non-zero. The command line, its output and `anyhow` live
//! here, not in the library.

use clap::Parser;

mod cli;

fn main() -> std::process::ExitCode {
    // Exit quietly when stdout closes early (`leafhil … | head`), as Unix tools do, rather
    // than panic in println!.
    // SAFETY: resetting a signal's disposition to the default, before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = cli::Cli::parse();
    match cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("leafhil: {e:#}");
            match e.downcast_ref::<cli::Status>() {
                Some(s) => std::process::ExitCode::from(s.code),
                None => std::process::ExitCode::FAILURE,
            }
        }
    }
}
