//! The overlap ratio of an image and a fragment.
//!
//! Definition (bilateral, like 2D3D-MATR's patch-level ground truth, whose positives need
//! min(ratio_img, ratio_pcd) > 0.3):
//!
//! - **cloud side** `ratio_cloud`: the share of the fragment's (voxelised) points that the image
//!   sees: the point, mapped by `cloud_to_image`, lies in front of the camera, projects (nearest
//!   pixel) inside the image onto a pixel with valid depth `d`, and `|z - d| <= tolerance`. The
//!   depth test makes it occlusion-aware: a point hidden behind a nearer surface does not count.
//! - **image side** `ratio_image`: the share of the image's valid depth pixels (every
//!   `image_stride`-th pixel) whose back-projected point has a fragment point within
//!   `tolerance` (3D, k-d tree).
//! - **overlap** = min(ratio_cloud, ratio_image): a pair is kept only when the image sees much
//!   of the fragment *and* the fragment covers much of the image; either alone can be high for
//!   a useless pair (a small fragment inside a wide view, or a view of one wall of a big cloud).
//!
//! Tolerance: 3.75 cm by default, the 3D distance below which 2D3D-MATR's ground truth counts
//! a pixel and a point as corresponding (1.5 voxels of 2.5 cm). Kinect depth noise at 3 m
//! (about 1.5 cm) and the dataset's pose error stay well below it.

use glass_geometry::knn::KdTree3;
use glass_geometry::{DepthMap, Intrinsics, Se3};

use crate::error::Result;

/// Points closer to the camera plane than this are not projected (m).
const MIN_PROJECTION_DEPTH_M: f64 = 1e-6;

/// Settings of the overlap ratio.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OverlapParams {
    /// Largest depth difference (cloud side) and 3D distance (image side) of an overlap, m.
    pub tolerance_m: f64,
    /// Every `image_stride`-th pixel (in u and v) of the image is tested on the image side.
    pub image_stride: usize,
}

impl Default for OverlapParams {
    fn default() -> Self {
        Self {
            tolerance_m: 0.0375,
            image_stride: 4,
        }
    }
}

/// Both sides of an overlap and their minimum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Overlap {
    pub ratio_cloud: f64,
    pub ratio_image: f64,
}

impl Overlap {
    /// min(ratio_cloud, ratio_image): the pair's overlap ratio.
    pub fn ratio(&self) -> f64 {
        self.ratio_cloud.min(self.ratio_image)
    }
}

/// The cloud side: share of `fragment` points (fragment frame, m) that the image with depth
/// `depth` sees, `cloud_to_image` mapping them into its camera frame.
pub fn cloud_side_ratio(
    fragment: &[[f32; 3]],
    depth: &DepthMap,
    intrinsics: &Intrinsics,
    cloud_to_image: &Se3,
    tolerance_m: f64,
) -> f64 {
    if fragment.is_empty() {
        return 0.0;
    }
    let seen = fragment
        .iter()
        .filter(|p| {
            let q = cloud_to_image.apply([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]);
            let Some(pixel) = intrinsics.project(q, MIN_PROJECTION_DEPTH_M) else {
                return false;
            };
            let (u, v) = (pixel.u.round(), pixel.v.round());
            if u < 0.0 || v < 0.0 {
                return false;
            }
            depth
                .get(u as usize, v as usize)
                .is_some_and(|d| (q[2] - f64::from(d)).abs() <= tolerance_m)
        })
        .count();
    seen as f64 / fragment.len() as f64
}

/// The image side: share of the image's valid depth pixels (every `image_stride`-th) with a
/// fragment point within `tolerance_m`; `fragment_tree` holds the fragment (fragment frame).
/// An image without valid depth has ratio 0.
pub fn image_side_ratio(
    fragment_tree: &KdTree3,
    depth: &DepthMap,
    intrinsics: &Intrinsics,
    cloud_to_image: &Se3,
    tolerance_m: f64,
    image_stride: usize,
) -> Result<f64> {
    let (points_image, _) = depth.back_project(intrinsics, image_stride);
    if points_image.is_empty() {
        return Ok(0.0);
    }
    let points_cloud = cloud_to_image.inverse().apply_points(&points_image);
    let nearest = fragment_tree.knn_batch(&points_cloud, 1)?;
    let tolerance_m2 = (tolerance_m * tolerance_m) as f32;
    let covered = nearest
        .sq_dist_m2
        .iter()
        .filter(|&&d2| d2 <= tolerance_m2)
        .count();
    Ok(covered as f64 / points_image.len() as f64)
}

/// Both sides of the overlap of a fragment (points and their tree) with an image.
pub fn overlap(
    fragment: &[[f32; 3]],
    fragment_tree: &KdTree3,
    depth: &DepthMap,
    intrinsics: &Intrinsics,
    cloud_to_image: &Se3,
    params: &OverlapParams,
) -> Result<Overlap> {
    Ok(Overlap {
        ratio_cloud: cloud_side_ratio(
            fragment,
            depth,
            intrinsics,
            cloud_to_image,
            params.tolerance_m,
        ),
        ratio_image: image_side_ratio(
            fragment_tree,
            depth,
            intrinsics,
            cloud_to_image,
            params.tolerance_m,
            params.image_stride,
        )?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// A fronto-parallel wall at 2 m filling a small 40x30 image.
    fn wall(width: usize, height: usize, depth_m: f32) -> DepthMap {
        DepthMap::from_metres(width, height, vec![depth_m; width * height]).unwrap()
    }

    fn k() -> Intrinsics {
        Intrinsics::new(40.0, 40.0, 20.0, 15.0).unwrap()
    }

    /// The wall's pixels back-projected: a fragment identical to the image's view.
    fn wall_cloud(depth: &DepthMap) -> Vec<[f32; 3]> {
        depth.back_project(&k(), 1).0
    }

    #[test]
    fn identical_view_overlaps_fully() {
        let depth = wall(40, 30, 2.0);
        let cloud = wall_cloud(&depth);
        let tree = KdTree3::new(&cloud).unwrap();
        let o = overlap(
            &cloud,
            &tree,
            &depth,
            &k(),
            &Se3::identity(),
            &OverlapParams::default(),
        )
        .unwrap();
        assert_eq!((o.ratio_cloud, o.ratio_image), (1.0, 1.0));
    }

    #[test]
    fn shifted_view_overlaps_in_proportion_and_depth_test_rejects() {
        let depth = wall(40, 30, 2.0);
        let cloud = wall_cloud(&depth);
        let tree = KdTree3::new(&cloud).unwrap();
        // Half a view width sideways (x): 20 px at 2 m = 1 m.
        let shifted = Se3::new(Default::default(), Vector3::new(1.0, 0.0, 0.0));
        let params = OverlapParams {
            image_stride: 1,
            ..Default::default()
        };
        let o = overlap(&cloud, &tree, &depth, &k(), &shifted, &params).unwrap();
        assert!((o.ratio_cloud - 0.5).abs() < 0.03, "{o:?}");
        assert!((o.ratio_image - 0.5).abs() < 0.03, "{o:?}");
        // 10 cm further away: the depth test and the 3D test both fail.
        let behind = Se3::new(Default::default(), Vector3::new(0.0, 0.0, 0.1));
        let o = overlap(&cloud, &tree, &depth, &k(), &behind, &params).unwrap();
        assert_eq!(o.ratio(), 0.0);
    }

    #[test]
    fn image_without_depth_has_no_overlap() {
        let depth = wall(40, 30, 0.0);
        let cloud = wall_cloud(&wall(40, 30, 2.0));
        let tree = KdTree3::new(&cloud).unwrap();
        let o = overlap(
            &cloud,
            &tree,
            &depth,
            &k(),
            &Se3::identity(),
            &OverlapParams::default(),
        )
        .unwrap();
        assert_eq!(o.ratio(), 0.0);
    }
}
