//! Pass-through filtering: keep the volume above the conveying surface.

use crate::cloud::PointCloud;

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

/// The map of a camera-frame point into the platform frame through `t`,
/// kept when inside `crop`: the pass-through filter as one function, for
/// readers that filter while they decode.
pub fn platform_crop(t: &nalgebra::Isometry3<f64>, crop: Crop) -> impl Fn(&[f32; 3]) -> Option<[f32; 3]> + Sync {
    let m = t.rotation.to_rotation_matrix().into_inner().cast::<f32>();
    let r: [[f32; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]));
    let o: [f32; 3] = t.translation.vector.cast::<f32>().into();
    // Height first: most points are the surface itself and fail on z alone.
    move |p| {
        let z = r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + o[2];
        if z < crop.min_z_m || z > crop.max_z_m {
            return None;
        }
        let x = r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + o[0];
        let y = r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + o[1];
        let q = [x, y, z];
        crop.contains(&q).then_some(q)
    }
}

/// The points of a cloud mapped through `t` and kept when inside `crop`, in
/// one pass (a depth frame has ten times more points than lie above the
/// surface, so no transformed copy of the whole cloud is made), with the
/// colour of each kept point when `colors` are given.
pub fn transform_crop(
    points: &[[f32; 3]],
    colors: Option<&[[u8; 3]]>,
    t: &nalgebra::Isometry3<f64>,
    crop: &Crop,
) -> (Vec<[f32; 3]>, Option<Vec<[u8; 3]>>) {
    use rayon::prelude::*;
    const CHUNK: usize = 16384;
    let keep = platform_crop(t, *crop);
    let colors = colors.filter(|c| c.len() == points.len());
    // Each chunk's kept points and their colours.
    type Kept = (Vec<[f32; 3]>, Vec<[u8; 3]>);
    let parts: Vec<Kept> = points
        .par_chunks(CHUNK)
        .enumerate()
        .map(|(k, chunk)| {
            let (mut kept, mut kept_colors) = (Vec::new(), Vec::new());
            for (j, p) in chunk.iter().enumerate() {
                if let Some(q) = keep(p) {
                    kept.push(q);
                    if let Some(c) = colors {
                        kept_colors.push(c[k * CHUNK + j]);
                    }
                }
            }
            (kept, kept_colors)
        })
        .collect();
    let kept = parts.iter().flat_map(|p| p.0.iter().copied()).collect();
    let kept_colors = colors.map(|_| parts.iter().flat_map(|p| p.1.iter().copied()).collect());
    (kept, kept_colors)
}

/// The grey level (0–255, Rec. 601 weights) of an RGB colour.
pub fn grey_level(c: [u8; 3]) -> f32 {
    0.299 * c[0] as f32 + 0.587 * c[1] as f32 + 0.114 * c[2] as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::CloudFrame;

    #[test]
    fn crop_keeps_only_the_volume() {
        let c = PointCloud::new(
            CloudFrame::Platform,
            vec![[0.0, 0.0, 0.005], [0.0, 0.0, 0.1], [2.0, 0.0, 0.1], [0.0, 0.0, 3.0]],
        );
        let k = crop(&c, &Crop { min_z_m: 0.01, max_z_m: 1.0, x_m: Some((-1.0, 1.0)), y_m: None });
        assert_eq!(k.points, vec![[0.0, 0.0, 0.1]]);
    }
}
