//! The `matchfuse` binary: parse the arguments and run the command
//! (`matchfuse_cli::cli`); errors a user can fix print one message and exit 2.

use clap::Parser;

/// mimalloc keeps freed memory for reuse; glibc's malloc unmaps every large
/// buffer on free, and page-faulting image-sized buffers back in cost half
/// of SIFT's time (docs/benchmarks.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    let cli = matchfuse_cli::cli::Cli::parse();
    if let Err(e) = matchfuse_cli::cli::run(cli) {
        let code = e.chain().find_map(|c| c.downcast_ref::<matchfuse::Error>()).map(|e| e.exit_code()).unwrap_or(1);
        eprintln!("error: {}", matchfuse_cli::cli::error_message(&e));
        std::process::exit(code);
    }
}
