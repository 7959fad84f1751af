//! Pass-through filtering: keep the volume above the conveying surface.

use super::PointCloud;

/// The box of space kept by [`crop`], in the cloud's frame, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crop {
    /// Lowest height kept (just above the surface, so the surface itself goes).
    pub min_z_m: f32,
    /// Highest height kept.
    pub max_z_m: f32,
    /// Optional `x` range.
    pub x_m: Option<(f32, f32)>,
    /// Optional `y` range.
    pub y_m: Option<(f32, f32)>,
}

impl Crop {
    /// True when `p` lies inside.
    pub fn contains(&self, p: &[f32; 3]) -> bool {
        let inside = |v: f32, r: Option<(f32, f32)>| r.is_none_or(|(lo, hi)| v >= lo && v <= hi);
        p[2] >= self.min_z_m && p[2] <= self.max_z_m && inside(p[0], self.x_m) && inside(p[1], self.y_m)
    }
}

/// The points of `cloud` inside `crop` (colours follow).
pub fn crop(cloud: &PointCloud, crop: &Crop) -> PointCloud {
    let keep: Vec<bool> = cloud.points.iter().map(|p| crop.contains(p)).collect();
    let mut out = cloud.clone();
    out.retain_mask(&keep);
    out
}

/// The points of a cloud mapped through `t` and kept when inside `crop`, in
/// one pass (a depth frame has ten times more points than lie above the
/// surface, so no transformed copy of the whole cloud is made).
pub fn transform_crop(points: &[[f32; 3]], t: &nalgebra::Isometry3<f64>, crop: &Crop) -> Vec<[f32; 3]> {
    use rayon::prelude::*;
    let m = t.to_homogeneous().cast::<f32>();
    points
        .par_chunks(16384)
        .flat_map_iter(|chunk| {
            chunk
                .iter()
                .map(|p| {
                    let q = m.transform_point(&nalgebra::Point3::new(p[0], p[1], p[2]));
                    [q.x, q.y, q.z]
                })
                .filter(|q| crop.contains(q))
                .collect::<Vec<_>>()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::Frame;

    #[test]
    fn crop_keeps_only_the_volume() {
        let c = PointCloud::new(
            Frame::Platform,
            vec![[0.0, 0.0, 0.005], [0.0, 0.0, 0.1], [2.0, 0.0, 0.1], [0.0, 0.0, 3.0]],
        );
        let k = crop(&c, &Crop { min_z_m: 0.01, max_z_m: 1.0, x_m: Some((-1.0, 1.0)), y_m: None });
        assert_eq!(k.points, vec![[0.0, 0.0, 0.1]]);
    }
}
