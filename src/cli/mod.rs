//! The `leafhil` command line: argument parsing and the subcommands' I/O.
//!
//! Owns what a user types and what they read back; the work itself lives in the library
//! rooms. Errors are `anyhow` here and only here.

mod bench;
pub mod dbc;
pub mod export;
pub mod fit;
pub mod fmu;
pub mod link;
pub mod replay;
pub(crate) mod report;
mod road;
pub mod run;
mod tune;
mod ui;
mod xcp;

use clap::{Parser, Subcommand};

/// An outcome that is not a plain failure, with an exit status of its own that scripts can
/// tell apart (`verify`: 3, every whole row of a killed run verified).
#[derive(Debug)]
pub struct Status {
    /// The process's exit status.
    pub code: u8,
    /// What to say on stderr.
    pub message: String,
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Status {}

/// `verify`'s exit status for a record whose run was killed: every whole row verified bit for
/// bit, the run not finalised (0: a finalised record verified; 1: a mismatch or an error).
pub const EXIT_KILLED_VERIFIED: u8 = 3;

#[derive(Debug, Parser)]
#[command(
    name = "leafhil",
    version,
    about = "Real-time HIL emulator of truck leaf-spring suspensions over CAN"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Characterise a configured spring on the virtual test bench.
    Bench(bench::BenchArgs),
    /// Run the HIL loop against a rig controller.
    Run(run::RunArgs),
    /// Play the rig: load cases and traces through the DBC against the emulator.
    Replay(replay::ReplayArgs),
    /// Recompute a recorded run offline and check every output bit for bit.
    Verify(replay::VerifyArgs),
    /// Plots and tables of a recorded run.
    Report(replay::ReportArgs),
    /// A record in the formats other tools read: candump, ASC, BLF, RPC-III, MF4.
    Export(export::ExportArgs),
    /// Fit a model config's keys to measured rig runs (least squares, bounded).
    Fit(fit::FitArgs),
    /// A co-simulation FMU (FMI 3.0 or 2.0) of a model config, for a vehicle simulator.
    Fmu(fmu::FmuArgs),
    /// DBC tools.
    #[command(subcommand)]
    Dbc(dbc::DbcCommand),
    /// Change a tunable of a running loop through its console (`run --ui`).
    Tune(tune::TuneArgs),
    /// Inject a fault into a running loop through its console (`run --ui`).
    Inject(tune::InjectArgs),
    /// An ISO 8608 road under the truck's axles, as a CSV trace to replay.
    Road(road::RoadArgs),
    /// The CAN link: bitrate, state, queue, checked against a HIL config.
    #[command(subcommand)]
    Link(link::LinkCommand),
    /// The A2L file of the XCP slave's memory map (`run --xcp`), for CANape, INCA or pyxcp.
    A2l(xcp::A2lArgs),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Bench(a) => bench::run(a),
        Command::Run(a) => run::run(a),
        Command::Dbc(c) => dbc::run(c),
        Command::Replay(a) => replay::run(a),
        Command::Verify(a) => replay::verify(a),
        Command::Report(a) => replay::report(a),
        Command::Export(a) => export::run(a),
        Command::Fit(a) => fit::run(a),
        Command::Fmu(a) => fmu::run(a),
        Command::Link(c) => link::run(c),
        Command::Road(a) => road::run(a),
        Command::Tune(a) => tune::run(a),
        Command::Inject(a) => tune::inject(a),
        Command::A2l(a) => xcp::a2l(a),
    }
}
