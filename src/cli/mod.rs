//! The `matchfuse` command line as a library: the arguments (`args`), one
//! function per command (`commands`, `bench`), and the error report. The
//! binary parses and calls [`run`]; errors a user can fix (bad files,
//! configs, values) print one message and exit 2 (`Error::exit_code`).

pub mod args;
mod bench;
mod commands;
pub mod fuse;

pub use args::Cli;
use args::{BenchCommand, Command};
use matchfuse::Error;

/// Run one parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run(a) => commands::run(a),
        Command::Compare(a) => commands::compare(a),
        Command::Ba(a) => commands::ba(a),
        Command::Fragments(a) => commands::fragments(a),
        Command::Synth(a) => commands::synth(a),
        Command::Info(a) => commands::info(a),
        Command::CheckPoses(a) => commands::check_poses(a),
        Command::Ate(a) => commands::ate(a),
        Command::Fuse(a) => commands::fuse(a),
        Command::Export(a) => commands::export(a),
        Command::PlyInfo(a) => commands::ply_info(a),
        Command::Register(a) => commands::register(a),
        Command::Describe(a) => commands::describe(a),
        Command::Stage(a) => commands::stage(a),
        Command::Train(a) => commands::train(a),
        Command::Bench { what } => match what {
            BenchCommand::Sift(a) => bench::sift(a),
            BenchCommand::Registration(a) => bench::registration(a),
            BenchCommand::Keypoints(a) => bench::keypoints(a),
            BenchCommand::Describe(a) => bench::describe(a),
            BenchCommand::Convnet(a) => bench::convnet(a),
        },
        Command::Check(a) => commands::check(a),
    }
}

/// A usage error unless `ok`: `FLAG VALUE: expected WHAT`.
pub(crate) fn check_value(ok: bool, flag: &str, value: impl std::fmt::Display, what: &str) -> Result<(), Error> {
    if ok {
        Ok(())
    } else {
        Err(Error::Usage(format!("{flag} {value}: expected {what}")))
    }
}

/// The error and its causes joined by ": ", leaving out a cause its
/// predecessor already spells out (an I/O error names its OS cause itself).
pub fn error_message(e: &anyhow::Error) -> String {
    let mut message = String::new();
    for cause in e.chain().map(|c| c.to_string()) {
        if message.ends_with(&cause) {
            continue;
        }
        if !message.is_empty() {
            message.push_str(": ");
        }
        message.push_str(&cause);
    }
    message
}
