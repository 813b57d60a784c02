//! The camera renderer: every ground pixel is ray-cast into the town's material raster (with
//! distance-dependent mip levels, so far markings blur instead of shimmering), the sky is a
//! gradient, and every solid (agents and buildings, the very boxes that are annotated) is
//! rasterised face by face with near-plane clipping and a z-buffer. Depth is the exact ray–plane
//! intersection per pixel, so occlusion order is exact. Faces are painted by class (windows,
//! wheels, lights, clothing, stripes) and lit by a per-scene sun; thin things (pedestrians,
//! cyclists, cones) are cut to their silhouettes.

use glam::{DMat3, DVec2, DVec3};
use momad_dataloader::portable_math::PortableMath;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::agent::{Look, LookStyle};
use super::obb::{Face, Obb};
use super::raster::{CELLS_PER_M, GroundRaster, Material};
use super::seed::lattice_noise;

/// Near clipping plane (m).
pub const NEAR: f64 = 0.05;
/// Mip levels above the raster (level k has 2^k cells per texel).
const MIP_LEVELS: usize = 6;

/// Per-scene light and atmosphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lighting {
    /// Unit vector towards the sun (global).
    pub sun: DVec3,
    /// Ambient term.
    pub ambient: f32,
    /// Direct-sun term.
    pub diffuse: f32,
    /// Sky colour at the zenith.
    pub zenith: [f32; 3],
    /// Sky colour at the horizon (also the fog colour).
    pub horizon: [f32; 3],
    /// Overall exposure.
    pub exposure: f32,
    /// Distance at which fog reaches 63 % (m).
    pub fog: f32,
}

impl Lighting {
    /// A random daytime lighting (clear, hazy or overcast).
    pub fn random(rng: &mut ChaCha8Rng) -> Self {
        let az = rng.random_range(0.0..std::f64::consts::TAU);
        let el = rng.random_range(0.35..1.2f64);
        let sun = DVec3::new(el.pcos() * az.pcos(), el.pcos() * az.psin(), el.psin());
        let overcast = rng.random_bool(0.3);
        let (ambient, diffuse) = if overcast {
            (rng.random_range(0.62..0.75), rng.random_range(0.15..0.3))
        } else {
            (rng.random_range(0.42..0.55), rng.random_range(0.5..0.7))
        };
        let zenith = if overcast {
            [0.62, 0.64, 0.68]
        } else {
            [
                rng.random_range(0.22..0.35),
                rng.random_range(0.42..0.55),
                rng.random_range(0.78..0.92),
            ]
        };
        let horizon = if overcast {
            [0.78, 0.79, 0.8]
        } else {
            [0.72, 0.8, 0.9]
        };
        Lighting {
            sun,
            ambient,
            diffuse,
            zenith,
            horizon,
            exposure: rng.random_range(0.9..1.12),
            fog: rng.random_range(280.0..600.0),
        }
    }
}

/// The town's ground colours with mip levels.
#[derive(Debug, Clone)]
pub struct GroundTexture<'a> {
    palette: [[f32; 3]; Material::COUNT],
    raster: &'a GroundRaster,
    /// Level k (1-based) RGB texels, row-major, row 0 at y = 0.
    mips: Vec<(usize, usize, Vec<[u8; 3]>)>,
    salt: u64,
}

fn rgb8(c: [f32; 3]) -> [f32; 3] {
    [c[0] / 255.0, c[1] / 255.0, c[2] / 255.0]
}

impl<'a> GroundTexture<'a> {
    /// Builds the texture of a town raster. `boston` picks the Boston palette.
    pub fn new(raster: &'a GroundRaster, boston: bool, salt: u64) -> Self {
        let mut palette = [[0.0f32; 3]; Material::COUNT];
        palette[Material::Grass as usize] = rgb8(if boston {
            [88.0, 96.0, 62.0]
        } else {
            [60.0, 92.0, 46.0]
        });
        palette[Material::Asphalt as usize] = rgb8(if boston {
            [64.0, 64.0, 67.0]
        } else {
            [74.0, 74.0, 77.0]
        });
        palette[Material::Shoulder as usize] = rgb8(if boston {
            [74.0, 72.0, 70.0]
        } else {
            [84.0, 82.0, 80.0]
        });
        palette[Material::Sidewalk as usize] = rgb8(if boston {
            [150.0, 146.0, 140.0]
        } else {
            [168.0, 162.0, 150.0]
        });
        palette[Material::Kerb as usize] = rgb8([190.0, 190.0, 184.0]);
        palette[Material::PaintWhite as usize] = rgb8([222.0, 222.0, 216.0]);
        palette[Material::PaintYellow as usize] = rgb8([214.0, 168.0, 40.0]);
        palette[Material::Building as usize] = rgb8([70.0, 70.0, 70.0]);
        let mut tex = Self {
            palette,
            raster,
            mips: Vec::new(),
            salt,
        };
        let (mut w, mut h) = (raster.width(), raster.height());
        let mut prev: Option<Vec<[u8; 3]>> = None;
        let mut prev_w = w;
        for _ in 0..MIP_LEVELS {
            let (nw, nh) = (w.div_ceil(2), h.div_ceil(2));
            let mut data = vec![[0u8; 3]; nw * nh];
            for y in 0..nh {
                for x in 0..nw {
                    let mut acc = [0.0f32; 3];
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let (sx, sy) = ((2 * x + dx).min(w - 1), (2 * y + dy).min(h - 1));
                        let c = match &prev {
                            None => tex.texel0(sx as i64, sy as i64),
                            Some(p) => {
                                let t = p[sy * prev_w + sx];
                                [
                                    f32::from(t[0]) / 255.0,
                                    f32::from(t[1]) / 255.0,
                                    f32::from(t[2]) / 255.0,
                                ]
                            }
                        };
                        for k in 0..3 {
                            acc[k] += c[k] * 0.25;
                        }
                    }
                    data[y * nw + x] = acc.map(|v| (v * 255.0 + 0.5).clamp(0.0, 255.0) as u8);
                }
            }
            tex.mips.push((nw, nh, data.clone()));
            prev = Some(data);
            prev_w = nw;
            w = nw;
            h = nh;
        }
        tex
    }

    /// Colour of one raster cell (palette plus fine and blotchy noise).
    fn texel0(&self, ix: i64, iy: i64) -> [f32; 3] {
        let m = Material::from_u8(self.raster.cell(ix, iy));
        let base = self.palette[m as usize];
        let (fine, blotch) = match m {
            Material::Grass => (0.10, 0.08),
            Material::Asphalt | Material::Shoulder => (0.05, 0.05),
            Material::Sidewalk => (0.04, 0.03),
            Material::PaintWhite | Material::PaintYellow => (0.06, 0.08),
            _ => (0.03, 0.02),
        };
        let n1 = lattice_noise(ix, iy, self.salt) - 0.5;
        let n2 = lattice_noise(ix >> 5, iy >> 5, self.salt ^ 0x5151) - 0.5;
        let f = 1.0 + fine * n1 * 2.0 + blotch * n2 * 2.0;
        // Sidewalk slabs: darker joints every metre.
        let joint = if m == Material::Sidewalk && (ix.rem_euclid(10) == 0 || iy.rem_euclid(10) == 0)
        {
            0.85
        } else {
            1.0
        };
        base.map(|c| c * f * joint)
    }

    /// Ground colour at a global point for a pixel footprint of `footprint` metres.
    pub fn sample(&self, p: DVec2, footprint: f64) -> [f32; 3] {
        let cells = footprint * CELLS_PER_M;
        // floor(log2(cells)) from the exponent bits (cells ≥ 1 is a normal float).
        let level = if cells < 2.0 {
            0
        } else {
            ((((cells.to_bits() >> 52) & 0x7ff) as i64 - 1023) as usize).min(MIP_LEVELS)
        };
        let floor = |v: f64| {
            let t = v as i64;
            t - i64::from((t as f64) > v)
        };
        let ix = floor(p.x * CELLS_PER_M);
        let iy = floor(p.y * CELLS_PER_M);
        if level == 0 {
            return self.texel0(ix, iy);
        }
        let (w, h, data) = &self.mips[level - 1];
        let (x, y) = (ix >> level, iy >> level);
        if x < 0 || y < 0 || x >= *w as i64 || y >= *h as i64 {
            return self.palette[Material::Grass as usize];
        }
        let t = data[y as usize * w + x as usize];
        [
            f32::from(t[0]) / 255.0,
            f32::from(t[1]) / 255.0,
            f32::from(t[2]) / 255.0,
        ]
    }
}

/// A solid to render: a box, how it looks, and which annotation target it is (if any).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solid {
    /// Geometry (global frame).
    pub obb: Obb,
    /// Appearance.
    pub look: Look,
    /// Index of the annotation target for visibility statistics.
    pub target: Option<usize>,
}

/// A camera for one image: intrinsics and camera → global pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Focal x (px).
    pub fx: f64,
    /// Focal y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// Camera → global rotation (optical axes).
    pub rotation: DMat3,
    /// Camera centre (global).
    pub center: DVec3,
}

/// A rendered image and per-target pixel statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// RGB8 pixels, row-major.
    pub rgb: Vec<u8>,
    /// `(target, silhouette pixels, visible pixels)` for every target that covers a pixel.
    pub coverage: Vec<(usize, u32, u32)>,
}

fn shade_sky(light: &Lighting, up: f64) -> [f32; 3] {
    let e = (up.max(0.0) as f32).sqrt();
    std::array::from_fn(|k| light.horizon[k] + (light.zenith[k] - light.horizon[k]) * e)
}

fn fog(c: [f32; 3], light: &Lighting, dist: f64) -> [f32; 3] {
    let f = 1.0 - (-(dist as f32) / light.fog).pexp();
    std::array::from_fn(|k| c[k] + (light.horizon[k] - c[k]) * f)
}

/// The pixel buffers of one image being drawn.
struct Canvas {
    /// Linear colour per pixel.
    color: Vec<[f32; 3]>,
    /// Ray parameter of the nearest surface (`∞`: none yet).
    depth: Vec<f64>,
    /// The solid drawn at each pixel (`u32::MAX`: none).
    owner: Vec<u32>,
    /// Whether the pixel shows the ground.
    is_ground: Vec<bool>,
}

/// The camera ray direction through the centre of pixel `(px, py)`, camera frame, `z = 1`.
fn pixel_ray(view: &View, px: usize, py: usize) -> DVec3 {
    DVec3::new(
        (px as f64 + 0.5 - view.cx) / view.fx,
        (py as f64 + 0.5 - view.cy) / view.fy,
        1.0,
    )
}

/// Renders one image: the solids (depth-tested), then the ground and sky where none was drawn,
/// soft shadows on the ground, and the 8-bit image with a little lattice noise.
pub fn render(
    view: &View,
    ground: &GroundTexture<'_>,
    solids: &[Solid],
    light: &Lighting,
    salt: u64,
) -> Frame {
    let (w, h) = (view.width, view.height);
    let mut canvas = Canvas {
        color: vec![[0.0f32; 3]; w * h],
        depth: vec![f64::INFINITY; w * h],
        owner: vec![u32::MAX; w * h],
        is_ground: vec![false; w * h],
    };
    let silhouette = draw_solids(view, solids, light, &mut canvas);
    draw_ground_and_sky(view, ground, light, &mut canvas);
    draw_shadows(view, solids, light, &mut canvas);
    let mut visible = vec![0u32; solids.len()];
    for &o in &canvas.owner {
        if o != u32::MAX {
            visible[o as usize] += 1;
        }
    }
    let mut coverage = Vec::new();
    for (si, covered) in silhouette {
        if let Some(t) = solids[si].target {
            coverage.push((t, covered, visible[si]));
        }
    }
    let mut rgb = vec![0u8; w * h * 3];
    for (i, px) in canvas.color.iter().enumerate() {
        let n = (lattice_noise((i % w) as i64, (i / w) as i64, salt) - 0.5) * 0.025;
        for k in 0..3 {
            rgb[i * 3 + k] = ((px[k] * light.exposure + n) * 255.0 + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
    Frame { rgb, coverage }
}

/// Draws every solid's visible faces, depth-tested; returns `(solid, pixels its faces covered)`
/// for the solids that covered any.
fn draw_solids(
    view: &View,
    solids: &[Solid],
    light: &Lighting,
    canvas: &mut Canvas,
) -> Vec<(usize, u32)> {
    let w = view.width;
    let r = view.rotation;
    let rt = r.transpose();
    let c = view.center;
    let mut silhouette: Vec<(usize, u32)> = Vec::new();
    for (si, s) in solids.iter().enumerate() {
        let corners = s.obb.corners();
        let cam: Vec<DVec3> = corners.iter().map(|p| rt * (*p - c)).collect();
        if cam.iter().all(|p| p.z < NEAR) {
            continue;
        }
        let mut covered = 0u32;
        for face in Face::ALL {
            let n_w = s.obb.rotate_out(face.normal());
            let n_c = rt * n_w;
            let idx = face.corners();
            let poly: Vec<DVec3> = idx.iter().map(|&k| cam[k]).collect();
            if n_c.dot(poly[0]) >= 0.0 {
                continue;
            }
            let clipped = clip_near(&poly);
            if clipped.len() < 3 {
                continue;
            }
            let plane_d = n_c.dot(clipped[0]);
            let lit = light.ambient
                + light.diffuse * n_w.dot(light.sun).max(0.0) as f32
                + if face == Face::Top { 0.06 } else { 0.0 };
            raster_polygon(view, &clipped, |px, py| {
                let dc = pixel_ray(view, px, py);
                let den = n_c.dot(dc);
                if den.abs() < 1e-12 {
                    return;
                }
                let t = plane_d / den;
                if t <= NEAR * 0.5 {
                    return;
                }
                let pw = c + r * (dc * t);
                let local = s.obb.to_local(pw);
                let Some(base) = paint(&s.look, face, local, s.obb.half) else {
                    return;
                };
                covered += 1;
                let i = py * w + px;
                if t < canvas.depth[i] {
                    canvas.depth[i] = t;
                    canvas.owner[i] = si as u32;
                    canvas.color[i] = fog(base.map(|v| v * lit), light, t * dc.length());
                }
            });
        }
        if covered > 0 {
            silhouette.push((si, covered));
        }
    }
    silhouette
}

/// Ground and sky where no solid was drawn. A ray that reaches the ground has passed every
/// solid it could meet (solids stand above the ground), so the ground never hides a solid.
fn draw_ground_and_sky(
    view: &View,
    ground: &GroundTexture<'_>,
    light: &Lighting,
    canvas: &mut Canvas,
) {
    let (w, h) = (view.width, view.height);
    let r = view.rotation;
    let c = view.center;
    let ground_light = light.ambient + light.diffuse * light.sun.z.max(0.0) as f32;
    for py in 0..h {
        for px in 0..w {
            let dc = pixel_ray(view, px, py);
            let dw = r * dc;
            let len = dw.length();
            let i = py * w + px;
            if canvas.owner[i] != u32::MAX {
                continue;
            }
            if dw.z < -1e-9 {
                let t = -c.z / dw.z;
                let dist = t * len;
                if dist < 3000.0 {
                    let p = c + dw * t;
                    let grazing = (-dw.z / len).max(0.02);
                    let footprint = dist / view.fx.min(view.fy) / grazing.sqrt();
                    let g = ground.sample(p.truncate(), footprint);
                    canvas.color[i] = fog(g.map(|v| v * ground_light), light, dist);
                    canvas.depth[i] = t;
                    canvas.is_ground[i] = true;
                    continue;
                }
            }
            canvas.color[i] = shade_sky(light, dw.z / len);
        }
    }
}

/// Soft shadows on the ground: each solid's footprint swept away from the sun (at most 25 m
/// of height), each ground pixel darkened once.
fn draw_shadows(view: &View, solids: &[Solid], light: &Lighting, canvas: &mut Canvas) {
    let w = view.width;
    let rt = view.rotation.transpose();
    let c = view.center;
    let mut shadowed = vec![false; canvas.color.len()];
    let sun_h = light.sun.truncate() / light.sun.z.max(0.25);
    for s in solids {
        let fp = s.obb.footprint();
        let hgt = s.obb.half.z * 2.0;
        let shift = -sun_h * hgt.min(25.0);
        let mut pts: Vec<DVec2> = fp.to_vec();
        pts.extend(fp.iter().map(|p| *p + shift));
        let hull = convex_hull(pts);
        let poly: Vec<DVec3> = hull
            .iter()
            .map(|p| rt * (DVec3::new(p.x, p.y, 0.01) - c))
            .collect();
        let clipped = clip_near(&poly);
        if clipped.len() < 3 {
            continue;
        }
        let strength = 0.45 * light.diffuse / (light.ambient + light.diffuse);
        raster_polygon(view, &clipped, |px, py| {
            let i = py * w + px;
            if canvas.is_ground[i] && !shadowed[i] {
                shadowed[i] = true;
                canvas.color[i] = canvas.color[i].map(|v| v * (1.0 - strength));
            }
        });
    }
}

/// Clips a planar polygon (camera coordinates) to `z ≥ NEAR` (Sutherland–Hodgman).
pub fn clip_near(poly: &[DVec3]) -> Vec<DVec3> {
    let mut out = Vec::with_capacity(poly.len() + 2);
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let (ina, inb) = (a.z >= NEAR, b.z >= NEAR);
        if ina {
            out.push(a);
        }
        if ina != inb {
            let t = (NEAR - a.z) / (b.z - a.z);
            out.push(a + (b - a) * t);
        }
    }
    out
}

/// Calls `f(px, py)` for every pixel whose centre lies inside the projection of a convex
/// polygon given in camera coordinates (all vertices at `z ≥ NEAR`). Edges are inclusive.
fn raster_polygon(view: &View, poly: &[DVec3], mut f: impl FnMut(usize, usize)) {
    let pts: Vec<DVec2> = poly
        .iter()
        .map(|p| DVec2::new(view.fx * p.x / p.z + view.cx, view.fy * p.y / p.z + view.cy))
        .collect();
    let n = pts.len();
    let area: f64 = (0..n).map(|i| pts[i].perp_dot(pts[(i + 1) % n])).sum();
    if area.abs() < 1e-12 {
        return;
    }
    let sign = area.signum();
    let (mut x0, mut y0, mut x1, mut y1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for p in &pts {
        x0 = x0.min(p.x);
        y0 = y0.min(p.y);
        x1 = x1.max(p.x);
        y1 = y1.max(p.y);
    }
    let px0 = (x0 - 0.5).ceil().max(0.0) as i64;
    let py0 = (y0 - 0.5).ceil().max(0.0) as i64;
    let px1 = ((x1 - 0.5).floor() as i64).min(view.width as i64 - 1);
    let py1 = ((y1 - 0.5).floor() as i64).min(view.height as i64 - 1);
    if px1 < px0 || py1 < py0 {
        return;
    }
    let edges: Vec<(DVec2, DVec2)> = (0..n)
        .map(|i| (pts[i], pts[(i + 1) % n] - pts[i]))
        .collect();
    for py in py0..=py1 {
        let y = py as f64 + 0.5;
        for px in px0..=px1 {
            let q = DVec2::new(px as f64 + 0.5, y);
            if edges
                .iter()
                .all(|(a, e)| e.perp_dot(q - *a) * sign >= -1e-9)
            {
                f(px as usize, py as usize);
            }
        }
    }
}

fn convex_hull(mut pts: Vec<DVec2>) -> Vec<DVec2> {
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: DVec2, a: DVec2, b: DVec2| (a - o).perp_dot(b - o);
    let mut lower: Vec<DVec2> = Vec::new();
    for &p in &pts {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(p);
    }
    let mut upper: Vec<DVec2> = Vec::new();
    for &p in pts.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

const GLASS: [f32; 3] = [0.13, 0.16, 0.21];
const TYRE: [f32; 3] = [0.05, 0.05, 0.05];
const SKIN: [f32; 3] = [0.78, 0.6, 0.48];
const HAIR: [f32; 3] = [0.1, 0.08, 0.06];

/// `x mod p` for `p > 0`, in `[0, p)` (cheaper than `rem_euclid`).
fn wrap(x: f64, p: f64) -> f64 {
    x - (x / p).floor() * p
}

fn scale(c: [f32; 3], f: f32) -> [f32; 3] {
    c.map(|v| v * f)
}

/// The colour of a box surface point, or `None` where the thing's silhouette leaves the box
/// empty. `q` is in the box frame, `half` the half extents.
pub fn paint(look: &Look, face: Face, q: DVec3, half: DVec3) -> Option<[f32; 3]> {
    let (l, w, h) = (half.x * 2.0, half.y * 2.0, half.z * 2.0);
    let z = q.z + half.z; // height above the box bottom
    let s = Surface {
        fx: q.x / l, // −0.5 … 0.5, front positive
        fy: q.y / w,
        fz: z / h,
        z,
        x: q.x,
        q,
        body: look.primary,
        second: look.secondary,
        side: matches!(face, Face::Left | Face::Right),
        half,
        l,
        h,
        style: look.style,
    };
    match look.style {
        LookStyle::Car => paint_car(&s, face),
        LookStyle::Truck => paint_truck(&s, face),
        LookStyle::Bus => paint_bus(&s, face),
        LookStyle::Trailer => paint_trailer(&s, face),
        LookStyle::Construction => paint_construction(&s, face),
        LookStyle::Rider => paint_rider(&s, face),
        LookStyle::Person | LookStyle::Worker => paint_person(&s, face),
        LookStyle::Barrier => paint_barrier(&s, face),
        LookStyle::Cone => paint_cone(&s, face),
        LookStyle::Trunk => paint_trunk(&s, face),
        LookStyle::Canopy => paint_canopy(&s, face),
        LookStyle::Building => paint_building(&s, face),
    }
}

/// A point on a box face in the box's own terms, shared by the per-style painters.
#[derive(Debug, Clone, Copy)]
struct Surface {
    /// Along the length, −0.5 … 0.5, front positive.
    fx: f64,
    /// Across the width, −0.5 … 0.5.
    fy: f64,
    /// Height fraction, 0 … 1.
    fz: f64,
    /// Height above the box bottom (m).
    z: f64,
    /// Along the length (m), front positive.
    x: f64,
    /// The point in the box frame (m).
    q: DVec3,
    /// Primary colour.
    body: [f32; 3],
    /// Secondary colour.
    second: [f32; 3],
    /// A side face (left or right).
    side: bool,
    /// Half extents (m).
    half: DVec3,
    /// Length (m).
    l: f64,
    /// Height (m).
    h: f64,
    /// The painting style.
    style: LookStyle,
}

impl Surface {
    /// Inside a wheel of `radius` centred `wx` along the length, resting on the ground.
    fn wheel(&self, wx: f64, radius: f64) -> bool {
        (self.x - wx).powi(2) + (self.z - radius).powi(2) < radius * radius
    }

    /// Inside the rim of that wheel.
    fn rim(&self, wx: f64, radius: f64) -> bool {
        (self.x - wx).powi(2) + (self.z - radius).powi(2) < (radius * 0.45).powi(2)
    }
}

/// The colour of a Car surface point (`None`: outside its silhouette).
fn paint_car(s: &Surface, face: Face) -> Option<[f32; 3]> {
    let Surface {
        fx,
        fy,
        fz,
        body,
        half,
        ..
    } = *s;
    let wheel = |wx: f64, radius: f64| s.wheel(wx, radius);
    let rim = |wx: f64, radius: f64| s.rim(wx, radius);
    Some(match face {
        Face::Top => {
            if !(-0.36..=0.22).contains(&fx) {
                scale(body, 0.92)
            } else if !(-0.28..=0.12).contains(&fx) {
                GLASS
            } else {
                scale(body, 0.95)
            }
        }
        Face::Front => {
            if fz < 0.18 {
                [0.12, 0.12, 0.12]
            } else if (0.3..0.45).contains(&fz) && fy.abs() > 0.3 {
                [0.95, 0.95, 0.88]
            } else if (0.25..0.42).contains(&fz) && fy.abs() < 0.2 {
                [0.08, 0.08, 0.09]
            } else if (0.57..0.92).contains(&fz) && fy.abs() < 0.44 {
                GLASS
            } else {
                body
            }
        }
        Face::Back => {
            if fz < 0.16 {
                [0.12, 0.12, 0.12]
            } else if (0.35..0.5).contains(&fz) && fy.abs() > 0.28 {
                [0.72, 0.05, 0.05]
            } else if (0.22..0.32).contains(&fz) && fy.abs() < 0.12 {
                [0.85, 0.85, 0.8]
            } else if (0.58..0.88).contains(&fz) && fy.abs() < 0.42 {
                GLASS
            } else {
                body
            }
        }
        Face::Left | Face::Right => {
            let (wf, wr, r) = (half.x - 0.85, -half.x + 0.8, 0.33);
            if wheel(wf, r) || wheel(wr, r) {
                if rim(wf, r) || rim(wr, r) {
                    [0.5, 0.5, 0.52]
                } else {
                    TYRE
                }
            } else if fz < 0.12 {
                [0.08, 0.08, 0.08]
            } else if (0.56..0.9).contains(&fz) && fx.abs() < 0.36 && (fx - 0.02).abs() > 0.025 {
                GLASS
            } else {
                body
            }
        }
        Face::Bottom => [0.05, 0.05, 0.05],
    })
}

/// The colour of a Truck surface point (`None`: outside its silhouette).
fn paint_truck(s: &Surface, face: Face) -> Option<[f32; 3]> {
    let Surface {
        fy,
        fz,
        z,
        x,
        body,
        second,
        half,
        ..
    } = *s;
    let wheel = |wx: f64, radius: f64| s.wheel(wx, radius);
    Some({
        let cab = x > half.x - 2.2;
        let colour = if cab { body } else { second };
        match face {
            Face::Top => scale(colour, 0.9),
            Face::Front => {
                if (0.5..0.8).contains(&fz) && fy.abs() < 0.45 {
                    GLASS
                } else if (0.15..0.25).contains(&fz) && fy.abs() > 0.35 {
                    [0.95, 0.95, 0.88]
                } else if fz < 0.3 && fy.abs() < 0.3 {
                    [0.1, 0.1, 0.1]
                } else {
                    body
                }
            }
            Face::Back => {
                if fy.abs() < 0.01 || fz < 0.1 {
                    [0.15, 0.15, 0.15]
                } else if fz < 0.2 && fy.abs() > 0.35 {
                    [0.72, 0.05, 0.05]
                } else {
                    second
                }
            }
            Face::Left | Face::Right => {
                let r = 0.48;
                if wheel(half.x - 1.1, r) || wheel(-half.x + 1.3, r) || wheel(-half.x + 2.4, r) {
                    TYRE
                } else if z < 0.55 {
                    [0.1, 0.1, 0.1]
                } else if cab && (0.55..0.82).contains(&fz) && x > half.x - 1.6 {
                    GLASS
                } else if !cab && (0.42..0.5).contains(&fz) {
                    scale(body, 0.8)
                } else {
                    colour
                }
            }
            Face::Bottom => TYRE,
        }
    })
}

/// The colour of a Bus surface point (`None`: outside its silhouette).
fn paint_bus(s: &Surface, face: Face) -> Option<[f32; 3]> {
    let Surface {
        fy,
        fz,
        x,
        body,
        second,
        half,
        ..
    } = *s;
    let wheel = |wx: f64, radius: f64| s.wheel(wx, radius);
    Some(match face {
        Face::Top => scale(body, 0.85),
        Face::Front => {
            if fz > 0.92 && fy.abs() < 0.35 {
                [1.0, 0.62, 0.1]
            } else if (0.3..0.9).contains(&fz) && fy.abs() < 0.46 {
                GLASS
            } else if (0.1..0.18).contains(&fz) && fy.abs() > 0.33 {
                [0.95, 0.95, 0.88]
            } else {
                body
            }
        }
        Face::Back => {
            if (0.6..0.88).contains(&fz) && fy.abs() < 0.42 {
                GLASS
            } else if (0.12..0.22).contains(&fz) && fy.abs() > 0.32 {
                [0.72, 0.05, 0.05]
            } else {
                body
            }
        }
        Face::Left | Face::Right => {
            let r = 0.5;
            if wheel(half.x - 2.4, r) || wheel(-half.x + 2.8, r) {
                TYRE
            } else if (0.44..0.86).contains(&fz)
                && wrap(x + half.x, 1.35) > 0.14
                && x < half.x - 0.4
            {
                GLASS
            } else if (0.16..0.24).contains(&fz) {
                second
            } else {
                body
            }
        }
        Face::Bottom => TYRE,
    })
}

/// The colour of a Trailer surface point (`None`: outside its silhouette).
fn paint_trailer(s: &Surface, face: Face) -> Option<[f32; 3]> {
    let Surface {
        fy, z, body, half, ..
    } = *s;
    let wheel = |wx: f64, radius: f64| s.wheel(wx, radius);
    Some(match face {
        Face::Left | Face::Right => {
            let r = 0.45;
            if wheel(-half.x + 1.0, r) || wheel(-half.x + 2.1, r) {
                TYRE
            } else if z < 0.9 {
                [0.12, 0.12, 0.12]
            } else {
                body
            }
        }
        Face::Back if fy.abs() < 0.012 => [0.15, 0.15, 0.15],
        Face::Bottom => TYRE,
        _ => {
            if z < 0.9 {
                [0.12, 0.12, 0.12]
            } else {
                body
            }
        }
    })
}

/// The colour of a Construction surface point (`None`: outside its silhouette).
fn paint_construction(s: &Surface, face: Face) -> Option<[f32; 3]> {
    let Surface {
        fy,
        fz,
        z,
        x,
        body,
        second,
        half,
        ..
    } = *s;
    let wheel = |wx: f64, radius: f64| s.wheel(wx, radius);
    Some(match face {
        Face::Left | Face::Right => {
            let r = 0.62;
            if wheel(half.x - 1.2, r) || wheel(-half.x + 1.3, r) {
                TYRE
            } else if (0.28..0.38).contains(&fz) {
                if wrap(((x + z) / 0.35).floor(), 2.0) < 1.0 {
                    second
                } else {
                    body
                }
            } else if fz > 0.6 && x > half.x - 2.0 {
                GLASS
            } else {
                body
            }
        }
        Face::Front if fz > 0.55 && fy.abs() < 0.42 => GLASS,
        Face::Bottom => TYRE,
        _ => body,
    })
}

/// The colour of a Rider surface point (`None`: outside its silhouette).
fn paint_rider(s: &Surface, face: Face) -> Option<[f32; 3]> {
    let Surface {
        fx,
        fy,
        fz,
        z,
        x,
        body,
        second,
        side,
        half,
        l,
        h,
        ..
    } = *s;
    Some({
        // Wheels and frame below, rider above; empty elsewhere.
        let lower = fz < 0.42;
        if side {
            let r = (0.42 * h).min(l * 0.22);
            let (wf, wr) = (half.x - r, -half.x + r);
            let ring = |wx: f64| {
                let d = ((x - wx).powi(2) + (z - r).powi(2)).sqrt();
                d < r && d > r * 0.72
            };
            if lower {
                if ring(wf) || ring(wr) {
                    TYRE
                } else if ((z - r).abs() < 0.05 && x.abs() < half.x - r)
                    || (x.abs() < 0.08 && z < 0.42 * h)
                {
                    scale(second, 0.6)
                } else {
                    return None;
                }
            } else if fx.abs() > 0.22 {
                return None;
            } else if fz > 0.86 {
                HAIR
            } else if fz > 0.62 {
                body
            } else {
                second
            }
        } else if face == Face::Top {
            if fx.abs() < 0.15 && fy.abs() < 0.3 {
                HAIR
            } else {
                return None;
            }
        } else if lower {
            if fy.abs() < 0.12 { TYRE } else { return None }
        } else if fz > 0.86 {
            if fy.abs() < 0.2 {
                if face == Face::Front { SKIN } else { HAIR }
            } else {
                return None;
            }
        } else if fz > 0.62 {
            body
        } else if fy.abs() < 0.3 {
            second
        } else {
            return None;
        }
    })
}

/// The colour of a Person | Worker surface point (`None`: outside its silhouette).
fn paint_person(s: &Surface, face: Face) -> Option<[f32; 3]> {
    let Surface {
        fx,
        fy,
        fz,
        body,
        second,
        side,
        style,
        ..
    } = *s;
    Some({
        // Silhouette in the face plane: legs, torso with arms, a narrower head.
        let lat = if side { fx } else { fy };
        let vest = style == LookStyle::Worker;
        if face == Face::Top {
            if fx * fx + fy * fy < 0.09 {
                HAIR
            } else {
                return None;
            }
        } else if fz < 0.47 {
            if lat.abs() > 0.4 || (!side && lat.abs() < 0.04) {
                return None;
            }
            if fz < 0.04 {
                [0.06, 0.06, 0.06]
            } else {
                second
            }
        } else if fz < 0.83 {
            if vest && ((0.62..0.66).contains(&fz) || (0.72..0.76).contains(&fz)) {
                [0.92, 0.92, 0.85]
            } else {
                body
            }
        } else if lat.abs() < 0.24 {
            if fz > 0.93 || (face != Face::Front && fz > 0.86) {
                if vest { [0.95, 0.85, 0.1] } else { HAIR }
            } else {
                SKIN
            }
        } else {
            return None;
        }
    })
}

/// The colour of a Barrier surface point (`None`: outside its silhouette).
fn paint_barrier(s: &Surface, face: Face) -> Option<[f32; 3]> {
    let Surface {
        z, q, body, second, ..
    } = *s;
    Some(match face {
        Face::Front | Face::Back => {
            if wrap(((q.y + z) / 0.3).floor(), 2.0) < 1.0 {
                body
            } else {
                second
            }
        }
        Face::Top => second,
        _ => scale(second, 0.9),
    })
}

/// The colour of a Cone surface point (`None`: outside its silhouette).
fn paint_cone(s: &Surface, face: Face) -> Option<[f32; 3]> {
    let Surface {
        fx,
        fy,
        fz,
        body,
        second,
        side,
        ..
    } = *s;
    Some({
        if fz < 0.07 {
            if face == Face::Top {
                return None;
            } else {
                [0.08, 0.08, 0.08]
            }
        } else {
            let lat = if side { fx } else { fy };
            let radius = 0.5 * (1.0 - 0.8 * fz);
            if face == Face::Top {
                if fx.abs() < 0.1 && fy.abs() < 0.1 {
                    body
                } else {
                    return None;
                }
            } else if lat.abs() > radius {
                return None;
            } else if (0.45..0.62).contains(&fz) || (0.7..0.78).contains(&fz) {
                second
            } else {
                body
            }
        }
    })
}

/// The colour of a Trunk surface point (`None`: outside its silhouette).
fn paint_trunk(s: &Surface, face: Face) -> Option<[f32; 3]> {
    let Surface {
        z,
        x,
        q,
        body,
        second,
        side,
        ..
    } = *s;
    Some({
        if face == Face::Top {
            return None;
        }
        let streak = wrap(if side { x } else { q.y } * 31.0 + z * 0.7, 1.0) < 0.4;
        if streak { second } else { body }
    })
}

/// The colour of a Canopy surface point (`None`: outside its silhouette).
fn paint_canopy(s: &Surface, face: Face) -> Option<[f32; 3]> {
    let Surface {
        fx,
        fy,
        fz,
        z,
        x,
        q,
        body,
        second,
        ..
    } = *s;
    Some({
        // A rounded crown: an ellipse in every face plane, leafy light and dark patches.
        let (a, b) = match face {
            Face::Top | Face::Bottom => (fx * 2.0, fy * 2.0),
            Face::Left | Face::Right => (fx * 2.0, fz * 2.0 - 1.0),
            Face::Front | Face::Back => (fy * 2.0, fz * 2.0 - 1.0),
        };
        if a * a + b * b > 1.0 {
            return None;
        }
        let leaf = (((x * 5.3).psin() * (q.y * 4.7).pcos() + (z * 6.1).psin()) * 0.5 + 0.5) as f32;
        let mix = |k: usize| second[k] + (body[k] - second[k]) * leaf;
        [mix(0), mix(1), mix(2)]
    })
}

/// The colour of a Building surface point (`None`: outside its silhouette).
fn paint_building(s: &Surface, face: Face) -> Option<[f32; 3]> {
    let Surface {
        z,
        x,
        q,
        body,
        second,
        side,
        half,
        ..
    } = *s;
    Some(match face {
        Face::Top => [0.35, 0.35, 0.36],
        Face::Bottom => [0.2, 0.2, 0.2],
        _ => {
            let along = if side { x + half.x } else { q.y + half.y };
            let floor = wrap(z, 3.2);
            let col = wrap(along, 2.6);
            let window = floor > 1.0 && floor < 2.4 && col > 0.6 && col < 2.0 && z > 0.8;
            if window {
                second
            } else if z < 0.8 {
                scale(body, 0.75)
            } else {
                body
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::{AgentKind, Look};
    use rand::SeedableRng;

    fn view_along_x() -> View {
        // Camera at (0, 0, 1.5) looking along global +x (optical z = +x, x = −y, y = −z).
        let rot = DMat3::from_cols(
            DVec3::new(0.0, -1.0, 0.0),
            DVec3::new(0.0, 0.0, -1.0),
            DVec3::new(1.0, 0.0, 0.0),
        );
        View {
            fx: 100.0,
            fy: 100.0,
            cx: 80.0,
            cy: 45.0,
            width: 160,
            height: 90,
            rotation: rot,
            center: DVec3::new(0.0, 0.0, 1.5),
        }
    }

    fn raster() -> GroundRaster {
        let mut r = GroundRaster::new(60.0, 60.0);
        r.fill_polygon(
            &[
                DVec2::new(0.0, 20.0),
                DVec2::new(60.0, 20.0),
                DVec2::new(60.0, 40.0),
                DVec2::new(0.0, 40.0),
            ],
            Material::Asphalt,
        );
        r
    }

    fn light() -> Lighting {
        Lighting {
            sun: DVec3::new(0.3, 0.2, 0.9).normalize(),
            ambient: 0.5,
            diffuse: 0.5,
            zenith: [0.3, 0.5, 0.9],
            horizon: [0.7, 0.8, 0.9],
            exposure: 1.0,
            fog: 400.0,
        }
    }

    #[test]
    fn near_box_occludes_far_box() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let look = Look::for_agent(AgentKind::Car, &mut rng);
        let near = Solid {
            obb: Obb::standing(DVec2::new(10.0, 0.0), 0.0, [4.0, 2.0, 1.6], 0.0),
            look,
            target: Some(0),
        };
        let far = Solid {
            obb: Obb::standing(DVec2::new(20.0, 0.0), 0.0, [4.0, 2.0, 1.6], 0.0),
            look,
            target: Some(1),
        };
        let r = raster();
        let tex = GroundTexture::new(&r, false, 1);
        // Same result whatever the drawing order.
        for solids in [vec![near, far], vec![far, near]] {
            let f = render(&view_along_x(), &tex, &solids, &light(), 0);
            let cov = |t: usize| f.coverage.iter().find(|c| c.0 == t).copied();
            let (_, n_cov, n_vis) = cov(0).expect("near covers pixels");
            assert_eq!(n_cov, n_vis, "nothing occludes the near box");
            let (_, f_cov, f_vis) = cov(1).expect("far covers pixels");
            assert!(
                f_vis < f_cov,
                "far box must be partly hidden: {f_vis}/{f_cov}"
            );
            // The far box is fully behind the near one in this view.
            assert_eq!(f_vis, 0);
        }
    }

    #[test]
    fn box_partly_behind_the_camera_is_clipped_not_dropped() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let look = Look::for_agent(AgentKind::Bus, &mut rng);
        // A bus from x = −4 to x = 8 beside the camera: its front half is in view.
        let bus = Solid {
            obb: Obb::standing(DVec2::new(2.0, 2.5), 0.0, [12.0, 2.6, 3.2], 0.0),
            look,
            target: Some(7),
        };
        let r = raster();
        let f = render(
            &view_along_x(),
            &GroundTexture::new(&r, false, 1),
            &[bus],
            &light(),
            0,
        );
        let (_, covered, visible) = f
            .coverage
            .iter()
            .find(|c| c.0 == 7)
            .copied()
            .expect("bus visible");
        assert!(covered > 500 && visible == covered, "{covered} {visible}");
    }

    #[test]
    fn ground_shows_the_raster() {
        let r = raster();
        let f = render(
            &view_along_x(),
            &GroundTexture::new(&r, false, 1),
            &[],
            &light(),
            0,
        );
        // Bottom centre looks at the grass in front of the camera (x ≈ 1.5…3 m, y ≈ 0), a pixel
        // slightly left of centre higher up looks at the asphalt band (y ∈ [20, 40]) … not in view;
        // top rows are sky (blue dominant).
        let px = |x: usize, y: usize| {
            let i = (y * 160 + x) * 3;
            [f.rgb[i], f.rgb[i + 1], f.rgb[i + 2]]
        };
        let sky = px(80, 2);
        assert!(sky[2] > sky[0], "sky {sky:?}");
        let grass = px(80, 88);
        assert!(
            grass[1] > grass[0] && grass[1] > grass[2],
            "grass {grass:?}"
        );
    }
}
