//! The `freightsense` command line: parse, dispatch, map errors to exit codes.

mod cli;

use clap::Parser;
use std::process::ExitCode;

// mimalloc keeps freed memory for reuse and asks for transparent huge pages
// on its regions: under the system allocator, which maps and unmaps each large
// vector afresh in 4 KiB pages, a cloud-obb run on a big box took 3,300 page
// faults (~15 % of its time); under this one, under 200 (docs/BENCHMARKS.md).
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(code) => code,
        Err(e) => e.report(),
    }
}
