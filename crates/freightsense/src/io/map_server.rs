//! The ROS map_server's map files: a PGM image and its YAML, as `map_saver`
//! writes them (trinary: occupied black, free white-ish, unknown grey).

use crate::error::{Error, Result};
use crate::occupancy_grid::{FREE, Grid, OCCUPIED};
use std::path::{Path, PathBuf};

/// PGM values map_saver writes: occupied 0, free 254, unknown 205.
const PGM_OCCUPIED: u8 = 0;
const PGM_FREE: u8 = 254;
const PGM_UNKNOWN: u8 = 205;

/// Writes `grid` to `pgm` (binary P5, the top row the grid's last, as the
/// image's bottom-left pixel is the map's origin) and its YAML beside it
/// (same name, `.yaml`); returns the YAML's path.
pub fn write_map(pgm: &Path, grid: &Grid) -> Result<PathBuf> {
    let l = &grid.layout;
    let mut bytes =
        format!("P5\n# freightsense occupancy-grid, {} m/cell\n{} {}\n255\n", l.resolution_m, l.width, l.height)
            .into_bytes();
    for row in grid.data.chunks_exact(l.width).rev() {
        bytes.extend(row.iter().map(|&v| match v {
            OCCUPIED => PGM_OCCUPIED,
            FREE => PGM_FREE,
            _ => PGM_UNKNOWN,
        }));
    }
    std::fs::write(pgm, bytes).map_err(|e| Error::io(pgm, e))?;
    let yaml_path = pgm.with_extension("yaml");
    let image = pgm.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    // map_server reads `image` relative to the YAML, which sits beside it.
    let yaml = format!(
        "image: {image}\nmode: trinary\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n",
        l.resolution_m, l.origin_m[0], l.origin_m[1]
    );
    std::fs::write(&yaml_path, yaml).map_err(|e| Error::io(&yaml_path, e))?;
    Ok(yaml_path)
}
