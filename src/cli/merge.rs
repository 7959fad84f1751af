//! `merge`: a sharded batch's outputs joined into the unsharded run's.

use freightsense::merge::{Part, join, plan};
use freightsense::{Error, Result};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// Join the outputs of a batch run as shards (`--shard K/N --shard-report
/// OUT.shard.json > OUT`) into the lines the unsharded run writes.
///
/// Each OUTPUT's report is read from OUTPUT.shard.json. Outputs of several
/// inputs (recordings or folders) may be given together: each input's shards
/// are joined in shard order, the inputs in the order they first appear.
/// Before a line is written the shards are checked to cover each input's
/// window once: the same subcommand and shard count, every shard present
/// once, the ranges end to end, every line inside its shard's range and as
/// many lines as its report says; a failed check exits 2 naming the file.
/// Stateless subcommands' lines pass through byte for byte; `height-layers`'
/// run totals and `vo-odometry`'s poses, indices and accumulated σ are
/// carried across the borders. stderr gets one summary line per shard
/// (lines, errors, seconds); exit 1 if any shard wrote an error record.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The shards' JSON Lines outputs, each with its report beside it (OUTPUT.shard.json).
    #[arg(value_name = "OUTPUT", required = true)]
    outputs: Vec<PathBuf>,
    /// Also write the joined lines into this Parquet table (see --out-parquet of the batch subcommands).
    #[arg(long, value_name = "F.parquet")]
    out_parquet: Option<PathBuf>,
}

/// Runs `merge`.
pub fn run(a: Args) -> Result<ExitCode> {
    let parts = a.outputs.iter().map(|p| Part::open(p)).collect::<Result<Vec<_>>>()?;
    let groups = plan(parts)?;
    let mut table = a.out_parquet.as_deref().map(freightsense::io::parquet::ParquetSpool::create).transpose()?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut gone = false;
    let mut write = |line: &str, v: &serde_json::Value| -> Result<()> {
        if let Some(t) = &mut table {
            t.push(v)?;
        }
        if gone {
            return Ok(());
        }
        match writeln!(out, "{line}") {
            // The reader went away (`| head`): nothing is lost that anyone reads.
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
                gone = true;
                Ok(())
            }
            other => other.map_err(|e| Error::io(std::path::Path::new("<stdout>"), e)),
        }
    };
    let (mut lines, mut errors) = (0usize, 0usize);
    for g in &groups {
        for s in join(g, &mut write)? {
            eprintln!(
                "freightsense merge: {} (shard {}): {} lines, {} errors, {:.2} s",
                s.output.display(),
                s.shard,
                s.lines,
                s.errors,
                s.seconds
            );
            lines += s.lines;
            errors += s.errors;
        }
    }

    match out.flush() {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            return Err(Error::io(std::path::Path::new("<stdout>"), e));
        }
        _ => {}
    }
    if let Some(t) = table {
        t.finish()?;
    }
    if errors > 0 {
        eprintln!("freightsense merge: {errors} of {lines} frames failed");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}
