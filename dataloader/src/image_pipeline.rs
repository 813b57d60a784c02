//! Camera image pipeline: JPEG decode, one affine warp (resize → crop → flip → rotate) into the
//! model's input size with bilinear sampling, photometric jitter, and normalisation to CHW `f32`.
//!
//! The warp is returned as a 3×3 matrix `A` mapping a source pixel `(u, v, 1)` to an input pixel;
//! the caller left-multiplies it into `lidar2img`, so the 3-D ground truth never changes
//! (docs/frames.md). Pixel `i` covers `[i, i + 1)` (centres at `i + 0.5`).
//!
//! Geometry follows SparseDrive: evaluation resizes so the source width maps onto the input width
//! and crops the bottom rows; training jitters the resize factor, the horizontal crop, flips and
//! rotates, with parameters drawn once per sequence group ([`ImagePipeline::sample_params`]).

use glam::{DMat3, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Errors of the image pipeline.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// The bytes are not a decodable JPEG.
    #[error("cannot decode JPEG: {0}")]
    Decode(#[from] image::ImageError),
}

/// Training-time augmentation ranges (all off = evaluation geometry).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugConfig {
    /// Relative resize jitter: the factor is drawn from `base · U(1 − j, 1 + j)` (SparseDrive's
    /// 0.40–0.47 around 0.44 is about 0.07).
    pub resize_jitter: f64,
    /// Maximum rotation about the crop centre (degrees).
    pub rotate_deg: f64,
    /// Probability of a horizontal flip.
    pub flip_prob: f64,
    /// Brightness jitter (added, in 0–255 units).
    pub brightness: f64,
    /// Contrast jitter (`U(1 − c, 1 + c)` multiplier).
    pub contrast: f64,
    /// Saturation jitter (`U(1 − s, 1 + s)` multiplier of the chroma).
    pub saturation: f64,
}

impl Default for AugConfig {
    fn default() -> Self {
        Self {
            resize_jitter: 0.07,
            rotate_deg: 5.4,
            flip_prob: 0.5,
            brightness: 32.0,
            contrast: 0.5,
            saturation: 0.5,
        }
    }
}

impl AugConfig {
    /// No augmentation.
    pub fn none() -> Self {
        Self {
            resize_jitter: 0.0,
            rotate_deg: 0.0,
            flip_prob: 0.0,
            brightness: 0.0,
            contrast: 0.0,
            saturation: 0.0,
        }
    }
}

/// Input geometry and normalisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageConfig {
    /// Model input width (pixels).
    pub input_width: u32,
    /// Model input height (pixels).
    pub input_height: u32,
    /// Per-channel mean (RGB, 0–255).
    pub mean: [f32; 3],
    /// Per-channel standard deviation (RGB, 0–255).
    pub std: [f32; 3],
    /// Training augmentation ranges.
    pub aug: AugConfig,
}

impl ImageConfig {
    /// ImageNet normalisation at the given input size, default augmentation.
    pub fn new(input_width: u32, input_height: u32) -> Self {
        Self {
            input_width,
            input_height,
            mean: [123.675, 116.28, 103.53],
            std: [58.395, 57.12, 57.375],
            aug: AugConfig::default(),
        }
    }
}

/// The augmentation of one image (drawn once per sequence group and camera-independent).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AugParams {
    /// Resize factor applied to the source image.
    pub resize: f64,
    /// Horizontal crop offset in resized pixels.
    pub crop_x: f64,
    /// Vertical crop offset in resized pixels (bottom crop).
    pub crop_y: f64,
    /// Horizontal flip.
    pub flip: bool,
    /// Rotation about the crop centre (degrees).
    pub rotate_deg: f64,
    /// Brightness offset (0–255 units).
    pub brightness: f64,
    /// Contrast factor.
    pub contrast: f64,
    /// Saturation factor.
    pub saturation: f64,
}

/// A decoded, warped and normalised image.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessedImage {
    /// `3 × H × W` normalised values, channel-major (RGB).
    pub chw: Vec<f32>,
    /// Source pixel `(u, v, 1)` → input pixel (row-major 3×3).
    pub affine: [[f64; 3]; 3],
}

/// Time spent in each stage (seconds), accumulated by [`ImagePipeline::process_timed`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// JPEG decoding.
    pub decode: f64,
    /// Warp, photometric jitter and normalisation.
    pub warp: f64,
}

/// The pipeline (stateless apart from its configuration).
#[derive(Debug, Clone)]
pub struct ImagePipeline {
    cfg: ImageConfig,
}

impl ImagePipeline {
    /// A pipeline for `cfg`.
    pub fn new(cfg: ImageConfig) -> Self {
        Self { cfg }
    }

    /// The configuration.
    pub fn config(&self) -> &ImageConfig {
        &self.cfg
    }

    /// Evaluation geometry: the source width maps onto the input width, bottom crop, no jitter.
    pub fn eval_params(&self, src_w: u32, src_h: u32) -> AugParams {
        let resize = self.cfg.input_width as f64 / src_w as f64;
        AugParams {
            resize,
            crop_x: 0.0,
            crop_y: (src_h as f64 * resize - self.cfg.input_height as f64).max(0.0),
            flip: false,
            rotate_deg: 0.0,
            brightness: 0.0,
            contrast: 1.0,
            saturation: 1.0,
        }
    }

    /// Training geometry drawn from `seed` (use the stream's per-group `aug_seed`).
    pub fn sample_params(&self, seed: u64, src_w: u32, src_h: u32) -> AugParams {
        let a = &self.cfg.aug;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut uniform = |lo: f64, hi: f64| {
            if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            }
        };
        let base = self.cfg.input_width as f64 / src_w as f64;
        let resize = base * uniform(1.0 - a.resize_jitter, 1.0 + a.resize_jitter);
        let new_w = src_w as f64 * resize;
        let new_h = src_h as f64 * resize;
        let crop_x = uniform(0.0, (new_w - self.cfg.input_width as f64).max(0.0));
        let crop_y = (new_h - self.cfg.input_height as f64).max(0.0);
        let flip = uniform(0.0, 1.0) < a.flip_prob;
        let rotate_deg = uniform(-a.rotate_deg, a.rotate_deg);
        let brightness = uniform(-a.brightness, a.brightness);
        let contrast = uniform(1.0 - a.contrast, 1.0 + a.contrast);
        let saturation = uniform(1.0 - a.saturation, 1.0 + a.saturation);
        AugParams {
            resize,
            crop_x,
            crop_y,
            flip,
            rotate_deg,
            brightness,
            contrast,
            saturation,
        }
    }

    /// The 3×3 affine of `p`: source pixel → input pixel.
    pub fn affine(&self, p: &AugParams) -> DMat3 {
        let w = self.cfg.input_width as f64;
        let h = self.cfg.input_height as f64;
        let scale = DMat3::from_diagonal(DVec3::new(p.resize, p.resize, 1.0));
        let crop = DMat3::from_translation(glam::DVec2::new(-p.crop_x, -p.crop_y));
        let flip = if p.flip {
            DMat3::from_cols(
                DVec3::new(-1.0, 0.0, 0.0),
                DVec3::new(0.0, 1.0, 0.0),
                DVec3::new(w, 0.0, 1.0),
            )
        } else {
            DMat3::IDENTITY
        };
        let c = glam::DVec2::new(w / 2.0, h / 2.0);
        let rot = DMat3::from_translation(c)
            * DMat3::from_angle(p.rotate_deg.to_radians())
            * DMat3::from_translation(-c);
        rot * flip * crop * scale
    }

    /// Decodes `jpeg` and warps it with `params`.
    ///
    /// # Errors
    /// [`ImageError::Decode`] when the bytes are not a valid JPEG.
    pub fn process(&self, jpeg: &[u8], params: &AugParams) -> Result<ProcessedImage, ImageError> {
        let mut t = StageTimes::default();
        self.process_timed(jpeg, params, &mut t)
    }

    /// [`ImagePipeline::process`] that adds the time of each stage to `times`.
    pub fn process_timed(
        &self,
        jpeg: &[u8],
        params: &AugParams,
        times: &mut StageTimes,
    ) -> Result<ProcessedImage, ImageError> {
        let t0 = std::time::Instant::now();
        let img = image::load_from_memory_with_format(jpeg, image::ImageFormat::Jpeg)?.into_rgb8();
        let t1 = std::time::Instant::now();
        let out = self.warp_rgb(img.width(), img.height(), img.as_raw(), params);
        times.decode += (t1 - t0).as_secs_f64();
        times.warp += t1.elapsed().as_secs_f64();
        Ok(out)
    }

    /// Warps an already decoded RGB8 image (row-major `width × height × 3`).
    pub fn warp_rgb(&self, width: u32, height: u32, rgb: &[u8], p: &AugParams) -> ProcessedImage {
        let a = self.affine(p);
        let inv = a.inverse();
        let (ow, oh) = (
            self.cfg.input_width as usize,
            self.cfg.input_height as usize,
        );
        let (sw, sh) = (width as usize, height as usize);
        let plane = ow * oh;
        let mut chw = vec![0.0f32; 3 * plane];
        let mean = self.cfg.mean;
        let std = self.cfg.std;
        let fetch = |x: isize, y: isize| -> [f32; 3] {
            if x < 0 || y < 0 || x as usize >= sw || y as usize >= sh {
                return [0.0; 3];
            }
            let i = (y as usize * sw + x as usize) * 3;
            [rgb[i] as f32, rgb[i + 1] as f32, rgb[i + 2] as f32]
        };
        for oy in 0..oh {
            for ox in 0..ow {
                let s = inv * DVec3::new(ox as f64 + 0.5, oy as f64 + 0.5, 1.0);
                // Continuous source position → index space (centres at integers).
                let fx = s.x - 0.5;
                let fy = s.y - 0.5;
                let x0 = fx.floor();
                let y0 = fy.floor();
                let wx = (fx - x0) as f32;
                let wy = (fy - y0) as f32;
                let (x0, y0) = (x0 as isize, y0 as isize);
                let c00 = fetch(x0, y0);
                let c10 = fetch(x0 + 1, y0);
                let c01 = fetch(x0, y0 + 1);
                let c11 = fetch(x0 + 1, y0 + 1);
                let mut px = [0.0f32; 3];
                for c in 0..3 {
                    px[c] = (c00[c] * (1.0 - wx) + c10[c] * wx) * (1.0 - wy)
                        + (c01[c] * (1.0 - wx) + c11[c] * wx) * wy;
                }
                let px = photometric(px, p);
                let o = oy * ow + ox;
                for c in 0..3 {
                    chw[c * plane + o] = (px[c] - mean[c]) / std[c];
                }
            }
        }
        let rows = a.transpose().to_cols_array_2d();
        ProcessedImage { chw, affine: rows }
    }
}

fn photometric(px: [f32; 3], p: &AugParams) -> [f32; 3] {
    if p.brightness == 0.0 && p.contrast == 1.0 && p.saturation == 1.0 {
        return px;
    }
    let b = p.brightness as f32;
    let c = p.contrast as f32;
    let s = p.saturation as f32;
    let mut v = [0.0f32; 3];
    for i in 0..3 {
        v[i] = (px[i] + b - 128.0) * c + 128.0;
    }
    let grey = 0.299 * v[0] + 0.587 * v[1] + 0.114 * v[2];
    for x in &mut v {
        *x = (grey + (*x - grey) * s).clamp(0.0, 255.0);
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pipeline(w: u32, h: u32) -> ImagePipeline {
        ImagePipeline::new(ImageConfig::new(w, h))
    }

    /// A source image whose pixel (x, y) has R = x, G = y, B = 7.
    fn ramp(w: u32, h: u32) -> Vec<u8> {
        let mut v = Vec::new();
        for y in 0..h {
            for x in 0..w {
                v.extend_from_slice(&[x as u8, y as u8, 7]);
            }
        }
        v
    }

    fn denorm(p: &ImagePipeline, img: &ProcessedImage, c: usize, x: usize, y: usize) -> f32 {
        let cfg = p.config();
        let plane = (cfg.input_width * cfg.input_height) as usize;
        img.chw[c * plane + y * cfg.input_width as usize + x] * cfg.std[c] + cfg.mean[c]
    }

    #[test]
    fn eval_geometry_is_identity_at_same_size() {
        let p = pipeline(40, 20);
        let params = p.eval_params(40, 20);
        assert_eq!(params.resize, 1.0);
        assert_eq!(params.crop_y, 0.0);
        let img = p.warp_rgb(40, 20, &ramp(40, 20), &params);
        for (x, y) in [(0, 0), (13, 7), (39, 19)] {
            assert!((denorm(&p, &img, 0, x, y) - x as f32).abs() < 1e-3);
            assert!((denorm(&p, &img, 1, x, y) - y as f32).abs() < 1e-3);
        }
    }

    #[test]
    fn affine_maps_source_pixels_to_where_the_warp_puts_them() {
        let p = ImagePipeline::new(ImageConfig {
            aug: AugConfig::default(),
            ..ImageConfig::new(64, 24)
        });
        for seed in 0..8 {
            let params = p.sample_params(seed, 128, 72);
            let src = ramp(128, 72);
            let a = p.affine(&params);
            // A source pixel centre lands at a = A·(u, v, 1); the output there reads back ≈ (u, v).
            let probe = DVec3::new(60.5, 40.5, 1.0);
            let q = a * probe;
            let (ox, oy) = (q.x.floor() as usize, q.y.floor() as usize);
            if ox > 0 && ox < 63 && oy > 0 && oy < 23 {
                let unphoto = AugParams {
                    brightness: 0.0,
                    contrast: 1.0,
                    saturation: 1.0,
                    ..params
                };
                let img = p.warp_rgb(128, 72, &src, &unphoto);
                let r = denorm(&p, &img, 0, ox, oy);
                let g = denorm(&p, &img, 1, ox, oy);
                // Within one pixel of the probe (the output centre is ≤ 0.5 px from q, and the
                // resize factor is ≤ 1, so the source distance is ≤ ~1 px).
                assert!(
                    (r - 60.0).abs() <= 1.5 && (g - 40.0).abs() <= 1.5,
                    "seed {seed}: ({r}, {g})"
                );
                assert_eq!(img.chw.len(), 3 * 64 * 24);
            } else {
                panic!("seed {seed}: probe left the crop at ({ox}, {oy})");
            }
        }
    }

    #[test]
    fn flip_mirrors_columns() {
        let p = ImagePipeline::new(ImageConfig {
            aug: AugConfig::none(),
            ..ImageConfig::new(40, 20)
        });
        let mut params = p.eval_params(40, 20);
        params.flip = true;
        let img = p.warp_rgb(40, 20, &ramp(40, 20), &params);
        assert!((denorm(&p, &img, 0, 0, 5) - 39.0).abs() < 1e-3);
        assert!((denorm(&p, &img, 0, 39, 5) - 0.0).abs() < 1e-3);
        let a = p.affine(&params);
        let q = a * DVec3::new(0.5, 5.5, 1.0);
        assert!((q.x - 39.5).abs() < 1e-12 && (q.y - 5.5).abs() < 1e-12);
    }

    #[test]
    fn bottom_crop_keeps_the_lower_rows() {
        let p = pipeline(40, 10);
        let params = p.eval_params(40, 20);
        assert_eq!(params.crop_y, 10.0);
        let img = p.warp_rgb(40, 20, &ramp(40, 20), &params);
        assert!((denorm(&p, &img, 1, 3, 0) - 10.0).abs() < 1e-3);
        assert!((denorm(&p, &img, 1, 3, 9) - 19.0).abs() < 1e-3);
    }

    #[test]
    fn params_are_deterministic_per_seed() {
        let p = pipeline(176, 64);
        assert_eq!(p.sample_params(5, 320, 180), p.sample_params(5, 320, 180));
        assert_ne!(p.sample_params(5, 320, 180), p.sample_params(6, 320, 180));
    }

    #[test]
    fn corrupt_jpeg_is_an_error() {
        let p = pipeline(8, 8);
        let params = p.eval_params(8, 8);
        assert!(matches!(
            p.process(b"\xff\xd8not a jpeg", &params),
            Err(ImageError::Decode(_))
        ));
    }

    #[test]
    fn decodes_a_real_jpeg() {
        let mut buf = Vec::new();
        let img = image::RgbImage::from_fn(32, 18, |x, y| {
            image::Rgb([(x * 8) as u8, (y * 14) as u8, 100])
        });
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, 95)
            .encode_image(&img)
            .unwrap();
        let p = pipeline(32, 18);
        let out = p.process(&buf, &p.eval_params(32, 18)).unwrap();
        assert!((denorm(&p, &out, 2, 10, 10) - 100.0).abs() < 6.0);
    }
}
