//! The real PCL milk-carton cloud in three PLY encodings reads to the same points.

use freightsense::io::ply::read_ply;
use std::path::Path;

fn read(name: &str) -> freightsense::cloud::PointCloud {
    read_ply(&Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata/real/milk").join(name)).unwrap()
}

#[test]
fn ascii_binary_le_float_and_binary_be_double_agree() {
    let ascii = read("milk_color_ascii.ply");
    let le = read("milk_color_binle_f32.ply");
    let be = read("milk_xyz_binbe_f64.ply");
    assert_eq!(ascii.len(), 13_704);
    assert_eq!(le.len(), 13_704);
    assert_eq!(be.len(), 13_704);
    for i in 0..le.len() {
        for k in 0..3 {
            assert_eq!(le.points[i][k], be.points[i][k], "point {i}: LE float and BE double hold the same values");
            assert!((ascii.points[i][k] - le.points[i][k]).abs() <= 1e-6, "point {i}: ASCII is rounded to 1e-6 m");
        }
    }
    assert_eq!(ascii.colors, le.colors, "both coloured encodings carry the same RGB");
    assert!(be.colors.is_none());
    let z: Vec<f32> = le.points.iter().map(|p| p[2]).collect();
    let (lo, hi) = z.iter().fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    assert!((lo - 0.714).abs() < 0.001 && (hi - 0.891).abs() < 0.001, "z from 0.714 to 0.891 m, as documented");
}
