//! `wormctl`: the softworm project's command line.
//!
//! **Owns**: the command line (argument parsing, reading and writing files, terminal
//! output, exit codes, figures). It has no physics of its own: numbers come from
//! `softworm-model`, file formats from `softworm-formats`.
//!
//! **Must not touch**: the model's equations or numerics, and the interchange formats
//! (change those in their crates, not by post-processing here). Inside the process
//! everything is SI; kPa and mm appear only in arguments, tables and files.
//!
//! Exit codes (see [`error`]): 0 success, 1 a failure of the program (solver, writing an
//! output), 2 bad input or configuration, 3 a run that completed but did not do its job or
//! a request the daemon refused, 4 no result (a search found nothing; no file written), 5 no
//! daemon answered. Errors are printed to stderr as one line, `error: <message>`. Outputs go
//! through [`output`]: checked before any work, written atomically.
//!
//! Adding a command: a new top-level group is a variant of [`Command`] with its own
//! module; a new model command is a variant of [`model_cmd::ModelCommand`] with a file
//! under `src/model_cmd/`.

mod calibrate_cmd;
mod calibrate_source;
mod characterize_cmd;
mod drive_cmd;
mod error;
mod limit_cmd;
mod model_cmd;
mod ops_cmd;
mod output;
mod plot;
mod pull_out_cmd;
mod recover_cmd;
mod replay_cmd;
mod rig_cmd;
mod scenario_file;
mod scene_png;
mod sim_cmd;
mod teleop_cmd;

use clap::{Parser, Subcommand};
use std::io::Write;
use std::process::ExitCode;

/// Command line of the softworm soft-actuator controller.
#[derive(Debug, Parser)]
#[command(
    name = "wormctl",
    version,
    about,
    propagate_version = true,
    after_help = "Exit codes: 0 ok; 1 program failure (solver, writing an output); 2 bad input or configuration; 3 run completed but failed (faulted, not inserted), or a request the daemon refused; 4 no result (nothing met the bounds, nothing recoverable; no file written); 5 no daemon answered (status, vent, stop, crawl, insert, set-pressure, teleop).\nLimits: input files 1 MiB (samples.csv 64 MiB, 500,000 rows; MCAP for calibrate 1 GiB, 500,000 tracker frames, 8,000,000 values; MCAP for replay 2 GiB each, 20,000,000 steps); design grid 200,000 candidates; see each command's --help."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Top-level command groups.
#[derive(Debug, Subcommand)]
enum Command {
    /// Run the physics model of one fiber-reinforced segment.
    Model(model_cmd::ModelArgs),
    /// Simulate the whole worm: controller, pneumatics and tube.
    Sim(sim_cmd::SimArgs),
    /// Run the gait on a valve board (real, or `wormctl rig`) through the driver, in real time.
    Drive(drive_cmd::DriveArgs),
    /// Serve a virtual valve board (the simulated plant behind the board protocol) on a
    /// pseudo-terminal, for host-side tests without hardware.
    Rig(rig_cmd::RigArgs),
    /// Make an unfinished or damaged MCAP recording (e.g. of a killed daemon) into a valid,
    /// indexed file: every complete message, schema, channel, metadata record and attachment.
    Recover(recover_cmd::RecoverArgs),
    /// Feed a recorded run (`sim tube-run --mcap`) back through the controller and check it
    /// gives the same commands at the same steps, bit for bit; lists where it does not.
    Replay(replay_cmd::ReplayArgs),
    /// Show a running wormd's state (over iceoryx2).
    Status(ops_cmd::StatusArgs),
    /// Vent every segment of a running wormd (always accepted).
    Vent(ops_cmd::PlainArgs),
    /// End any goal of a running wormd and vent.
    Stop(ops_cmd::PlainArgs),
    /// Start a crawl goal on a running wormd.
    Crawl(ops_cmd::CrawlArgs),
    /// Start the twist-and-insert goal on a running wormd (at the end plate).
    Insert(ops_cmd::InsertArgs),
    /// Hold one segment of a running wormd at a pressure (kPa).
    SetPressure(ops_cmd::SetPressureArgs),
    /// Drive a running wormd by hand in a terminal UI (manual mode, heartbeat-guarded).
    Teleop(teleop_cmd::TeleopArgs),
    /// Find the effect the nominal model lacks in a rig-data folder or an MCAP recording
    /// (`drive --mcap`, a daemon's folder), fit it and report the error before and after
    /// (docs/formats.md sections 2 and 4).
    Calibrate(calibrate_cmd::CalibrateArgs),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return clap_error(e),
    };
    init_tracing();
    // The commands that write files end cleanly when interrupted: the temporary files of
    // their outputs are removed (the old files stay). `drive`, `rig` and `teleop` handle
    // the signals themselves (a worm to vent, a board to stop, a terminal to restore).
    if !matches!(
        cli.command,
        Command::Drive(_) | Command::Rig(_) | Command::Teleop(_)
    ) {
        let _ = ctrlc::set_handler(|| {
            // Held to the exit: nothing makes a new temporary file after these are gone.
            let _held = output::remove_temporaries();
            let _ = writeln!(
                std::io::stderr(),
                "error: interrupted: outputs not finished were not written (the files there are unchanged)"
            );
            std::process::exit(i32::from(error::EXIT_FAILURE));
        });
    }
    let result = match cli.command {
        Command::Model(args) => model_cmd::run(args),
        Command::Sim(args) => sim_cmd::run_cmd(args),
        Command::Drive(args) => drive_cmd::run(args),
        Command::Rig(args) => rig_cmd::run(args),
        Command::Recover(args) => recover_cmd::run(args),
        Command::Replay(args) => replay_cmd::run(args),
        Command::Status(args) => ops_cmd::status(args),
        Command::Vent(args) => ops_cmd::vent(args),
        Command::Stop(args) => ops_cmd::stop(args),
        Command::Crawl(args) => ops_cmd::crawl(args),
        Command::Insert(args) => ops_cmd::insert(args),
        Command::SetPressure(args) => ops_cmd::set_pressure(args),
        Command::Teleop(args) => teleop_cmd::run(args),
        Command::Calibrate(args) => calibrate_cmd::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::debug!(error = ?e, "command failed");
            // If even stderr is gone there is nobody left to tell.
            let _ = writeln!(std::io::stderr(), "error: {}", error::one_line(&e));
            ExitCode::from(error::exit_code(&e))
        }
    }
}

/// Logs go to stderr, filtered by `RUST_LOG` (default: warnings only, so normal runs
/// print nothing but their results).
fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // Colour codes only for a terminal, not in a log file or a pipe.
        .with_ansi(std::io::stderr().is_terminal())
        .init();
}

/// Help and version go out as clap prints them; usage errors become one line (clap's
/// first paragraph, which holds the message) with exit code 2.
fn clap_error(e: clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    match e.kind() {
        ErrorKind::DisplayHelp
        | ErrorKind::DisplayVersion
        | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            let _ = e.print();
            ExitCode::from(if e.use_stderr() {
                error::EXIT_BAD_INPUT
            } else {
                0
            })
        }
        _ => {
            let rendered = e.render().to_string();
            let first: Vec<&str> = rendered
                .lines()
                .map(str::trim)
                .take_while(|l| !l.is_empty() && !l.starts_with("Usage:"))
                .collect();
            let message = first.join(" ");
            let message = message.strip_prefix("error: ").unwrap_or(&message);
            let _ = writeln!(std::io::stderr(), "error: {message} (see --help)");
            ExitCode::from(error::EXIT_BAD_INPUT)
        }
    }
}
