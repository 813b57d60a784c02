//! Targets of the auxiliary centre heatmap (`model.center`, CenterNet's): the centre of every
//! detection target box projected into each camera with the augmented projection (the image
//! affine included, as the model's), and per supervised FPN level and class a Gaussian around
//! the centre's cell — 1 at the cell, `σ = max(0.5, min(w, h) / 6)` cells from the box's
//! projected width `f·max(l, w)/z` and height `f·h/z`, drawn to `3σ`, overlaps merged by
//! maximum. Centres behind the camera (z < 0.5 m) or outside the image are skipped.

use momad_dataloader::image_pipeline::ProcessedImage;
use momad_dataloader::sample::Sample;
use momad_model::config::NUM_DET_CLASSES;
use momad_model::{CenterTargets, DetTargets, ModelConfig};

use crate::batch::{augmented_projection, dense_levels, focal_x, project_into_image};

/// Nearest depth (m) at which a centre is drawn.
const MIN_DEPTH_M: f32 = 0.5;

/// The heatmap targets of one sample from its detection targets.
pub fn center_targets(
    sample: &Sample,
    images: &[ProcessedImage],
    det: &DetTargets,
    config: &ModelConfig,
) -> CenterTargets {
    let n = sample.cameras.len();
    let sizes = dense_levels(config, config.center.levels);
    let mut levels: Vec<Vec<f32>> = sizes
        .iter()
        .map(|(lh, lw, _)| vec![0.0; n * NUM_DET_CLASSES * lh * lw])
        .collect();
    let mut centres = vec![0usize; sizes.len()];
    for (c, (cam, img)) in sample.cameras.iter().zip(images).enumerate() {
        let p = augmented_projection(&cam.lidar2img, &img.affine);
        let focal = focal_x(cam, img);
        for (b, &label) in det.boxes.iter().zip(&det.labels) {
            let centre = [b[0], b[1], b[2]];
            let Some((u, v, z)) = project_into_image(&p, &centre, MIN_DEPTH_M, config) else {
                continue;
            };
            let (length, width, height) = (b[3].exp(), b[4].exp(), b[5].exp());
            let extent_px = (focal * length.max(width) / z).min(focal * height / z);
            for (l, ((lh, lw, stride), level)) in sizes.iter().zip(levels.iter_mut()).enumerate() {
                let plane = &mut level[(c * NUM_DET_CLASSES + label) * lh * lw..][..lh * lw];
                let stride = *stride as f32;
                splat(plane, *lw, *lh, u / stride, v / stride, extent_px / stride);
                centres[l] += 1;
            }
        }
    }
    CenterTargets { levels, centres }
}

/// Draws one Gaussian into a `lh × lw` plane around the cell of `(x, y)` (cells).
fn splat(plane: &mut [f32], lw: usize, lh: usize, x: f32, y: f32, extent_cells: f32) {
    let (cx, cy) = ((x as usize).min(lw - 1), (y as usize).min(lh - 1));
    let sigma = (extent_cells / 6.0).max(0.5);
    let reach = (3.0 * sigma).ceil() as usize;
    for yy in cy.saturating_sub(reach)..(cy + reach + 1).min(lh) {
        for xx in cx.saturating_sub(reach)..(cx + reach + 1).min(lw) {
            let d2 = (xx as f32 - cx as f32).powi(2) + (yy as f32 - cy as f32).powi(2);
            let g = (-d2 / (2.0 * sigma * sigma)).exp();
            let cell = &mut plane[yy * lw + xx];
            *cell = cell.max(g);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_splat_peaks_at_one_in_its_cell_and_falls_off() {
        let (lw, lh) = (8, 5);
        let mut plane = vec![0.0; lw * lh];
        splat(&mut plane, lw, lh, 3.7, 2.2, 0.1);
        assert_eq!(plane[2 * lw + 3], 1.0);
        let right = plane[2 * lw + 4];
        assert!(
            (right - (-2.0f32).exp()).abs() < 1e-6,
            "σ 0.5 → e^-2, got {right}"
        );
        assert_eq!(plane[0], 0.0, "beyond 3σ nothing is drawn");
        // a wider box spreads further; the maximum merges with what is there
        let mut wide = plane.clone();
        splat(&mut wide, lw, lh, 3.0, 2.0, 12.0);
        assert_eq!(wide[2 * lw + 3], 1.0);
        assert!(wide[2 * lw + 5] > plane[2 * lw + 5]);
        assert!(wide.iter().zip(&plane).all(|(a, b)| a >= b));
        // centres on the last cell edge stay inside
        splat(&mut plane, lw, lh, 7.99, 4.99, 0.0);
        assert_eq!(plane[4 * lw + 7], 1.0);
    }
}
