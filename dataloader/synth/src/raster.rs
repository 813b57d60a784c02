//! The town's ground as a global-frame raster of materials at 10 cells per metre (the nuScenes map
//! resolution): asphalt, lane paint, zebra stripes, kerbs, sidewalks, grass. The camera renderer
//! ray-casts ground pixels into it, the lidar reads intensities from it, and the semantic-prior and
//! basemap PNGs are written from it.

use glam::DVec2;

use super::polyline::Polyline;

/// Cells per metre.
pub const CELLS_PER_M: f64 = 10.0;

/// Ground materials (stored as `u8`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u8)]
pub enum Material {
    /// Grass / terrain (everything off the road network).
    Grass = 0,
    /// Road surface.
    Asphalt = 1,
    /// Parking shoulder (asphalt of a slightly different tone).
    Shoulder = 2,
    /// Sidewalk paving.
    Sidewalk = 3,
    /// Kerb stone.
    Kerb = 4,
    /// White road paint (lane dividers, stop lines, zebra stripes).
    PaintWhite = 5,
    /// Yellow road paint (centre lines in Boston).
    PaintYellow = 6,
    /// Under a building (never visible; keeps later buildings apart).
    Building = 7,
}

impl Material {
    /// Number of materials.
    pub const COUNT: usize = 8;

    /// From the stored byte (unknown bytes read as grass).
    pub fn from_u8(v: u8) -> Self {
        match v {
            1 => Material::Asphalt,
            2 => Material::Shoulder,
            3 => Material::Sidewalk,
            4 => Material::Kerb,
            5 => Material::PaintWhite,
            6 => Material::PaintYellow,
            7 => Material::Building,
            _ => Material::Grass,
        }
    }

    /// Drivable surface (road, shoulder and the paint on them).
    pub fn is_drivable(self) -> bool {
        matches!(
            self,
            Material::Asphalt | Material::Shoulder | Material::PaintWhite | Material::PaintYellow
        )
    }
}

/// A material raster covering `[0, width/10] × [0, height/10]` m; row 0 is at y = 0.
#[derive(Debug, Clone)]
pub struct GroundRaster {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl GroundRaster {
    /// An all-grass raster covering `width_m × height_m` metres from the origin.
    pub fn new(width_m: f64, height_m: f64) -> Self {
        let width = (width_m * CELLS_PER_M).ceil().max(1.0) as usize;
        let height = (height_m * CELLS_PER_M).ceil().max(1.0) as usize;
        Self {
            width,
            height,
            data: vec![Material::Grass as u8; width * height],
        }
    }

    /// Width in cells.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in cells.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Raw cells, row-major, row 0 at y = 0.
    pub fn cells(&self) -> &[u8] {
        &self.data
    }

    /// Extent in metres.
    pub fn extent_m(&self) -> DVec2 {
        DVec2::new(self.width as f64, self.height as f64) / CELLS_PER_M
    }

    /// Cell value at integer cell coordinates (grass outside).
    #[inline]
    pub fn cell(&self, ix: i64, iy: i64) -> u8 {
        if ix < 0 || iy < 0 || ix >= self.width as i64 || iy >= self.height as i64 {
            return Material::Grass as u8;
        }
        self.data[iy as usize * self.width + ix as usize]
    }

    /// Material at a global point (grass outside the raster).
    pub fn at(&self, p: DVec2) -> Material {
        Material::from_u8(self.cell(
            (p.x * CELLS_PER_M).floor() as i64,
            (p.y * CELLS_PER_M).floor() as i64,
        ))
    }

    /// Calls `f(ix, iy)` for every cell whose centre lies inside `poly` (even-odd rule).
    fn for_cells_in(&self, poly: &[DVec2], mut f: impl FnMut(usize, usize)) {
        if poly.len() < 3 {
            return;
        }
        let (mut ymin, mut ymax) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in poly {
            ymin = ymin.min(p.y);
            ymax = ymax.max(p.y);
        }
        let r0 = ((ymin * CELLS_PER_M - 0.5).ceil().max(0.0)) as usize;
        let r1 = ((ymax * CELLS_PER_M - 0.5).floor()).min(self.height as f64 - 1.0);
        if r1 < 0.0 {
            return;
        }
        let r1 = r1 as usize;
        let mut xs: Vec<f64> = Vec::new();
        for row in r0..=r1 {
            let y = (row as f64 + 0.5) / CELLS_PER_M;
            xs.clear();
            let n = poly.len();
            for i in 0..n {
                let (a, b) = (poly[i], poly[(i + 1) % n]);
                if (a.y > y) != (b.y > y) {
                    xs.push(a.x + (y - a.y) * (b.x - a.x) / (b.y - a.y));
                }
            }
            xs.sort_by(f64::total_cmp);
            for pair in xs.chunks_exact(2) {
                let c0 = ((pair[0] * CELLS_PER_M - 0.5).ceil().max(0.0)) as usize;
                let c1 = (pair[1] * CELLS_PER_M - 0.5)
                    .floor()
                    .min(self.width as f64 - 1.0);
                if c1 < 0.0 {
                    continue;
                }
                for col in c0..=(c1 as usize) {
                    f(col, row);
                }
            }
        }
    }

    /// Paints a polygon.
    pub fn fill_polygon(&mut self, poly: &[DVec2], m: Material) {
        let w = self.width;
        let mut cells = Vec::new();
        self.for_cells_in(poly, |x, y| cells.push(y * w + x));
        for i in cells {
            self.data[i] = m as u8;
        }
    }

    /// Paints a polygon only over cells for which `keep(old)` is false.
    pub fn fill_polygon_over(
        &mut self,
        poly: &[DVec2],
        m: Material,
        keep: impl Fn(Material) -> bool,
    ) {
        let w = self.width;
        let mut cells = Vec::new();
        self.for_cells_in(poly, |x, y| cells.push(y * w + x));
        for i in cells {
            if !keep(Material::from_u8(self.data[i])) {
                self.data[i] = m as u8;
            }
        }
    }

    /// Whether every cell inside `poly` satisfies `pred`.
    pub fn all_in(&self, poly: &[DVec2], pred: impl Fn(Material) -> bool) -> bool {
        let mut ok = true;
        self.for_cells_in(poly, |x, y| {
            if !pred(Material::from_u8(self.data[y * self.width + x])) {
                ok = false;
            }
        });
        ok
    }

    /// Paints a polyline as a band `width` metres wide.
    pub fn stroke(&mut self, pts: &[DVec2], width: f64, m: Material) {
        for w in pts.windows(2) {
            let d = w[1] - w[0];
            let len = d.length();
            if len < 1e-9 {
                continue;
            }
            let n = DVec2::new(-d.y, d.x) / len * (width / 2.0);
            // Extend each piece by a little so that joints have no gaps.
            let e = d / len * (width / 2.0).min(0.05);
            self.fill_polygon(&[w[0] - n - e, w[1] - n + e, w[1] + n + e, w[0] + n - e], m);
        }
    }

    /// Paints a dashed polyline: `dash` metres painted, `gap` metres blank, starting with a dash.
    pub fn dashed(&mut self, pts: &[DVec2], width: f64, dash: f64, gap: f64, m: Material) {
        let line = Polyline::new(pts.to_vec());
        let total = line.length();
        let mut s = 0.0;
        while s < total {
            let e = (s + dash).min(total);
            let k = ((e - s) / 0.5).ceil().max(1.0) as usize;
            let piece: Vec<DVec2> = (0..=k)
                .map(|i| line.at(s + (e - s) * i as f64 / k as f64).0)
                .collect();
            self.stroke(&piece, width, m);
            s += dash + gap;
        }
    }

    /// Encodes the raster as an 8-bit grayscale PNG at 10 px/m, row 0 at the largest y (the
    /// orientation of nuScenes map masks), mapping every material through `level`.
    pub fn to_png(&self, level: impl Fn(Material) -> u8) -> Result<Vec<u8>, image::ImageError> {
        use image::ImageEncoder;
        let lut: [u8; 256] = std::array::from_fn(|v| level(Material::from_u8(v as u8)));
        let mut buf = vec![0u8; self.width * self.height];
        for row in 0..self.height {
            let src = &self.data[row * self.width..(row + 1) * self.width];
            let dst =
                &mut buf[(self.height - 1 - row) * self.width..(self.height - row) * self.width];
            for (d, s) in dst.iter_mut().zip(src) {
                *d = lut[*s as usize];
            }
        }
        let mut out = Vec::new();
        image::codecs::png::PngEncoder::new_with_quality(
            &mut out,
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Sub,
        )
        .write_image(
            &buf,
            self.width as u32,
            self.height as u32,
            image::ExtendedColorType::L8,
        )?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fill_counts_cell_centres() {
        let mut r = GroundRaster::new(10.0, 10.0);
        r.fill_polygon(
            &[
                DVec2::new(1.0, 1.0),
                DVec2::new(3.0, 1.0),
                DVec2::new(3.0, 2.0),
                DVec2::new(1.0, 2.0),
            ],
            Material::Asphalt,
        );
        let n = r
            .cells()
            .iter()
            .filter(|&&c| c == Material::Asphalt as u8)
            .count();
        assert_eq!(n, 20 * 10);
        assert_eq!(r.at(DVec2::new(2.0, 1.5)), Material::Asphalt);
        assert_eq!(r.at(DVec2::new(3.5, 1.5)), Material::Grass);
        assert!(r.all_in(
            &[
                DVec2::new(1.2, 1.2),
                DVec2::new(2.8, 1.2),
                DVec2::new(2.0, 1.8)
            ],
            |m| m == Material::Asphalt
        ));
        r.stroke(
            &[DVec2::new(0.0, 5.0), DVec2::new(10.0, 5.0)],
            0.2,
            Material::PaintWhite,
        );
        assert_eq!(r.at(DVec2::new(5.0, 5.05)), Material::PaintWhite);
        assert_eq!(r.at(DVec2::new(5.0, 5.25)), Material::Grass);
        let png = r
            .to_png(|m| if m == Material::Grass { 0 } else { 255 })
            .expect("png");
        let img = image::load_from_memory(&png).expect("decode").to_luma8();
        assert_eq!(img.dimensions(), (100, 100));
        // Row 0 of the image is the top (largest y): the painted line at y = 5 m is row 49/50.
        assert_eq!(img.get_pixel(50, 49)[0], 255);
        assert_eq!(img.get_pixel(20, 100 - 1 - 15)[0], 255);
    }
}
