use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = leafhil::cli::Cli::parse();
    match leafhil::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("leafhil: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
