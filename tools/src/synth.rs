//! A deterministic synthetic maritime clip: a moving sea texture with waves, sensor noise
//! and flickering sun glints (or, with a [`Sun`], a glitter shaped by the sun's place and
//! the waves' slopes), a drifting camera, a sky above the horizon that the
//! library's own horizon model computes for each frame's attitude, and swimmers and
//! boats with ground-truth boxes. Same parameters, same pixels, on every machine.

use maritime_roi::Attitude;
use maritime_roi::Horizon;

/// The part of the waves' slope variance from ripples too small to render ([`Sun`]); the
/// rest is the large-scale waves'.
const RIPPLE_SHARE: f32 = 0.5;

/// How much darker than without a [`Sun`] the sea, sky and objects are rendered: the
/// camera's exposure is set for the glitter, which leaves the water about grey level 35
/// (as on the Seagull sequence's frames beside the glitter).
const SUNLIT_EXPOSURE: f32 = 0.45;

/// Category of a ground-truth object (SeaDronesSee's numbering).
pub const SWIMMER: u32 = 1;
/// Category of a boat.
pub const BOAT: u32 = 2;

/// What to render.
#[derive(Clone, Debug)]
pub struct Params {
    /// Frame width in pixels (even).
    pub width: u32,
    /// Frame height in pixels (even).
    pub height: u32,
    /// Frames to render.
    pub frames: u32,
    /// Seed of every random choice.
    pub seed: u32,
    /// Camera altitude above the water, metres.
    pub altitude_m: f32,
    /// Mean elevation of the optical axis, degrees (negative = below the horizon).
    pub pitch_deg: f32,
    /// Amplitude of the roll oscillation, degrees.
    pub roll_amplitude_deg: f32,
    /// Focal length in pixels; 0 = 0.55 x width (a field of view of about 85 degrees).
    pub focal_length_px: f32,
    /// Swimmers in the scene.
    pub swimmers: u32,
    /// Boats in the scene.
    pub boats: u32,
    /// Camera drift over the sea, pixels per frame.
    pub drift_px: (f32, f32),
    /// The sun whose glitter lies on the water; `None`: sparse glints only.
    pub sun: Option<Sun>,
}

/// The sun, for a glitter where the waves' facets mirror it into the camera (Cox and
/// Munk's isotropic slope distribution): bright and dense where the mirroring facet is
/// nearly level, sparse towards the rim, a new set of sparkles in every frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sun {
    /// Elevation above the horizon, degrees.
    pub elevation_deg: f32,
    /// Azimuth against the camera's heading at the first frame, degrees (0: ahead,
    /// positive: to the right).
    pub azimuth_deg: f32,
    /// Azimuth at the last frame (the aircraft turns at a constant rate in between).
    pub end_azimuth_deg: f32,
    /// Wind speed, m/s: the variance of the waves' slopes is `0.003 + 0.00512 * wind`
    /// (Cox and Munk), so stronger wind spreads the glitter wider and sparser.
    pub wind_m_s: f32,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            width: 1280,
            height: 720,
            frames: 60,
            seed: 1,
            altitude_m: 60.0,
            pitch_deg: -12.0,
            roll_amplitude_deg: 2.0,
            focal_length_px: 0.0,
            swimmers: 4,
            boats: 1,
            drift_px: (0.8, 0.4),
            sun: None,
        }
    }
}

impl Params {
    /// The focal length in force.
    pub fn focal(&self) -> f32 {
        if self.focal_length_px > 0.0 {
            self.focal_length_px
        } else {
            0.55 * self.width as f32
        }
    }
}

/// A ground-truth box in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Truth {
    /// Left column.
    pub x: f32,
    /// Top row.
    pub y: f32,
    /// Width.
    pub w: f32,
    /// Height.
    pub h: f32,
    /// Category id (SeaDronesSee's numbering: [`SWIMMER`], [`BOAT`], ...).
    pub category: u32,
}

/// One rendered frame.
pub struct Frame {
    /// I420 pixels: Y, then U and V at half resolution.
    pub yuv: Vec<u8>,
    /// The attitude the frame was rendered with.
    pub attitude: Attitude,
    /// Objects visible in the frame (at least half inside it, below the horizon).
    pub truth: Vec<Truth>,
    /// Per column, the first row that shows sea (rows above are sky).
    pub sea_start: Vec<u32>,
}

fn hash(x: i32, y: i32, z: u32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x27d4_eb2d)
        ^ (y as u32).wrapping_mul(0x1656_67b1)
        ^ z.wrapping_mul(0x9e37_79b9);
    h ^= h >> 15;
    h = h.wrapping_mul(0x85eb_ca6b);
    h ^= h >> 13;
    h = h.wrapping_mul(0xc2b2_ae35);
    h ^= h >> 16;
    (h & 0xff_ffff) as f32 / 16_777_216.0
}

/// Smooth value noise in [0, 1) with features about `scale` pixels wide.
fn value_noise(x: f32, y: f32, scale: f32, seed: u32) -> f32 {
    let (fx, fy) = (x / scale, y / scale);
    let (x0, y0) = (fx.floor(), fy.floor());
    let (tx, ty) = (fx - x0, fy - y0);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let (ix, iy) = (x0 as i32, y0 as i32);
    let a = hash(ix, iy, seed);
    let b = hash(ix + 1, iy, seed);
    let c = hash(ix, iy + 1, seed);
    let d = hash(ix + 1, iy + 1, seed);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

struct Object {
    category: u32,
    /// Position in sea coordinates at frame 0, pixels.
    x: f32,
    y: f32,
    /// Own motion per frame.
    vx: f32,
    vy: f32,
    /// Half sizes.
    rx: f32,
    ry: f32,
    shade: f32,
}

/// The clip generator.
pub struct Synth {
    params: Params,
    objects: Vec<Object>,
}

impl Synth {
    /// Places the objects for the parameters.
    pub fn new(params: Params) -> Self {
        let (w, h) = (params.width as f32, params.height as f32);
        let scale = w / 1280.0;
        let mut objects = Vec::new();
        let mut draw = 0u32;
        let mut next = |seed: u32| {
            draw += 1;
            hash(draw as i32, 17, seed)
        };
        let sky_rows = Synth::sky_rows_for(&params, 0);
        for i in 0..params.swimmers + params.boats {
            let boat = i >= params.swimmers;
            let top = (sky_rows + 0.08 * h).min(0.8 * h);
            let (x, y) = (
                0.08 * w + next(params.seed) * 0.84 * w,
                top + next(params.seed) * (0.92 * h - top),
            );
            let angle = next(params.seed) * std::f32::consts::TAU;
            let speed = if boat { 1.2 } else { 0.25 } * scale;
            objects.push(Object {
                category: if boat { BOAT } else { SWIMMER },
                x,
                y,
                vx: speed * angle.cos(),
                vy: speed * angle.sin() * 0.4,
                rx: if boat {
                    26.0
                } else {
                    6.0 + 3.0 * next(params.seed)
                } * scale,
                ry: if boat {
                    9.0
                } else {
                    5.0 + 2.0 * next(params.seed)
                } * scale,
                shade: if boat {
                    225.0
                } else {
                    175.0 + 40.0 * next(params.seed)
                },
            });
        }
        Self { params, objects }
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The attitude of frame `t`: pitch and roll oscillate slowly around the mean.
    pub fn attitude(params: &Params, t: u32) -> Attitude {
        let phase = t as f32;
        Attitude {
            altitude_m: params.altitude_m,
            pitch_rad: (params.pitch_deg + 0.6 * (phase * std::f32::consts::TAU / 90.0).sin())
                .to_radians(),
            roll_rad: (params.roll_amplitude_deg * (phase * std::f32::consts::TAU / 70.0).sin())
                .to_radians(),
            yaw_rad: 0.0,
        }
    }

    fn sky_rows_for(params: &Params, t: u32) -> f32 {
        let attitude = Synth::attitude(params, t);
        let (w, h) = (params.width as f64, params.height as f64);
        Horizon::new(&attitude, params.focal() as f64, w, h)
            .map(|horizon| horizon.sea_rows(w / 2.0, h, 0.0).0 as f32)
            .unwrap_or(0.0)
    }

    /// Per pixel of frame `t`, the share of the water's facets there that mirror the sun
    /// into the camera (0 without a sun, above the horizon or where the sun is behind
    /// the facet). The camera looks along its pitch and roll from `altitude_m` over
    /// level water; each pixel's ray meets the water, and the facet that mirrors the sun
    /// along it has the normal halfway between the sun and the ray back to the camera.
    /// The waves' slopes are Cox and Munk's isotropic Gaussian: a large-scale part, a
    /// smooth field that drifts with the water (`sea`: the sea's offset in pixels), so
    /// that the sparkles gather on the faces of the waves, and the rest from ripples too
    /// small to see. The share is the ripples' slope density at the slope the facet
    /// needs less the wave's, over the fourth power of the facet tilt's cosine and the
    /// cosine of the ray's angle from the vertical (the glitter's radiance), scaled so
    /// that its mean is 1 looking straight down at level water in a wind of 5 m/s (and
    /// at most 1).
    fn glitter_share(&self, attitude: &Attitude, t: u32, sea: (f32, f32)) -> Vec<f32> {
        let p = &self.params;
        let (w, h) = (p.width as usize, p.height as usize);
        let Some(sun) = p.sun else {
            return vec![0.0; w * h];
        };
        // World axes: x ahead (the camera's heading), y to the right, z up.
        let along = t as f32 / (p.frames.max(2) - 1) as f32;
        let azimuth =
            (sun.azimuth_deg + (sun.end_azimuth_deg - sun.azimuth_deg) * along).to_radians();
        let elevation = sun.elevation_deg.to_radians();
        let to_sun = [
            elevation.cos() * azimuth.cos(),
            elevation.cos() * azimuth.sin(),
            elevation.sin(),
        ];
        let slope_variance = |wind: f32| 0.003 + 0.00512 * wind.max(0.0);
        let variance = slope_variance(sun.wind_m_s);
        let ripple_variance = RIPPLE_SHARE * variance;
        // Each component of the large-scale slope: the value noise's deviation from 0.5
        // (about 0.2) scaled to that part's variance (half of it per component).
        let wave_slope = ((1.0 - RIPPLE_SHARE) * variance / 2.0).sqrt() / 0.2;
        let peak = slope_variance(5.0) / ripple_variance;
        let (pitch, roll) = (attitude.pitch_rad, attitude.roll_rad);
        let forward = [pitch.cos(), 0.0, pitch.sin()];
        let (right0, down0) = ([0.0, 1.0, 0.0], [pitch.sin(), 0.0, -pitch.cos()]);
        let mix = |a: [f32; 3], b: [f32; 3], ca: f32, cb: f32| {
            [
                ca * a[0] + cb * b[0],
                ca * a[1] + cb * b[1],
                ca * a[2] + cb * b[2],
            ]
        };
        let right = mix(right0, down0, roll.cos(), roll.sin());
        let down = mix(down0, right0, roll.cos(), -roll.sin());
        let focal = p.focal();
        let wave_scale = 2.5 * p.width as f32 / 1280.0;
        let mut share = vec![0.0f32; w * h];
        for y in 0..h {
            let v = (y as f32 + 0.5 - h as f32 / 2.0) / focal;
            for x in 0..w {
                let u = (x as f32 + 0.5 - w as f32 / 2.0) / focal;
                let ray = mix(mix(forward, right, 1.0, u), down, 1.0, v);
                if ray[2] >= -1e-3 {
                    continue; // above the horizon
                }
                let length = (ray[0] * ray[0] + ray[1] * ray[1] + ray[2] * ray[2]).sqrt();
                let back = [-ray[0] / length, -ray[1] / length, -ray[2] / length];
                let half = [
                    back[0] + to_sun[0],
                    back[1] + to_sun[1],
                    back[2] + to_sun[2],
                ];
                if half[2] <= 0.05 * (half[0] * half[0] + half[1] * half[1]).sqrt() {
                    continue; // the facet would stand nearly upright
                }
                let needed = (-half[0] / half[2], -half[1] / half[2]);
                let tan2 = needed.0 * needed.0 + needed.1 * needed.1;
                let cos_tilt2 = 1.0 / (1.0 + tan2);
                // Two wave systems on different courses, each with crests 2.5 times
                // as long as its waves are wide: their sum changes shape from frame to
                // frame as real waves do, so the glitter cannot be predicted from the
                // frame before.
                let slope = |seed: u32| {
                    let mut sum = 0.0;
                    for (course, speed) in [((0.87f32, 0.5f32), 0.9f32), ((0.5, -0.87), 1.3)] {
                        let (sx, sy) = (x as f32 + sea.0, y as f32 + sea.1);
                        let crest = (course.0 * sx + course.1 * sy) / 2.5;
                        let across = -course.1 * sx + course.0 * sy - speed * t as f32;
                        sum += value_noise(crest, across, wave_scale, seed) - 0.5;
                    }
                    wave_slope * sum * std::f32::consts::FRAC_1_SQRT_2
                };
                let wave = (slope(p.seed ^ 0x51de), slope(p.seed ^ 0x0b1e));
                let (ex, ey) = (needed.0 - wave.0, needed.1 - wave.1);
                let density = (-(ex * ex + ey * ey) / ripple_variance).exp();
                share[y * w + x] = (peak * density / (cos_tilt2 * cos_tilt2 * back[2])).min(1.0);
            }
        }
        share
    }

    /// Renders frame `t`.
    #[allow(clippy::needless_range_loop)] // pixel loops read clearer with coordinates
    pub fn frame(&self, t: u32) -> Frame {
        let p = &self.params;
        let (w, h) = (p.width as usize, p.height as usize);
        let attitude = Synth::attitude(p, t);
        let horizon = Horizon::new(&attitude, p.focal() as f64, w as f64, h as f64);
        let sea_start: Vec<u32> = (0..w)
            .map(|x| {
                horizon.as_ref().map_or(0, |horizon| {
                    // Sky wherever any part of the pixel column's pixel sees sky.
                    let (start, _) = horizon.sea_rows(x as f64 + 0.5, h as f64, 0.0);
                    start.ceil() as u32
                })
            })
            .collect();
        let (dx, dy) = (p.drift_px.0 * t as f32, p.drift_px.1 * t as f32);
        let time = t as f32;
        let glitter = self.glitter_share(&attitude, t, (dx, dy));
        // A camera exposed for the sun's glitter renders everything else darker.
        let exposure = match p.sun {
            Some(_) => SUNLIT_EXPOSURE,
            None => 1.0,
        };
        let mut y_plane = vec![0u8; w * h];
        let mut u_full = vec![0f32; w * h];
        let mut v_full = vec![0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let (sx, sy) = (x as f32 + dx, y as f32 + dy);
                let index = y * w + x;
                let (luma, u, v) = if (y as u32) < sea_start[x] {
                    let above = (sea_start[x] as f32 - y as f32) / h as f32;
                    let cloud = value_noise(x as f32 + 2.0 * time, y as f32, 45.0, p.seed ^ 0xc10d);
                    (
                        exposure * (185.0 + 40.0 * above + 35.0 * (cloud - 0.5)),
                        135.0,
                        122.0,
                    )
                } else {
                    let waves = 7.0 * (sx * 0.11 + sy * 0.05 - time * 0.35).sin()
                        + 5.0 * (sx * -0.04 + sy * 0.13 - time * 0.22).sin()
                        + 3.0 * (sx * 0.21 - sy * 0.17 - time * 0.5).sin();
                    let texture = 14.0 * (value_noise(sx, sy, 6.0, p.seed) - 0.5);
                    let grain = 6.0 * (hash(x as i32, y as i32, t ^ p.seed.wrapping_mul(31)) - 0.5);
                    // Sun glints: a 2x2 speck at a few random sites of a 9 px lattice,
                    // each lit for two frames.
                    let site = ((sx / 9.0).floor() as i32, (sy / 9.0).floor() as i32);
                    let in_speck =
                        (sx - site.0 as f32 * 9.0) < 2.0 && (sy - site.1 as f32 * 9.0) < 2.0;
                    let lit = hash(site.0, site.1, (t / 2).wrapping_add(p.seed * 977)) > 0.99;
                    let glint = if in_speck && lit { 120.0 } else { 0.0 };
                    // The sun's glitter: the pixel's share of mirroring facets, times the
                    // ripples' own sparkle, new in every frame (0.5-1.5).
                    let sparkle = match glitter[index] > 0.0 {
                        true => {
                            let ripple = hash(sx as i32, sy as i32, t.wrapping_mul(7919) ^ p.seed);
                            230.0 * glitter[index] * (0.5 + ripple)
                        }
                        false => 0.0,
                    };
                    (
                        exposure * (78.0 + waves + texture + grain + glint) + sparkle,
                        142.0,
                        112.0,
                    )
                };
                y_plane[index] = luma.clamp(0.0, 255.0) as u8;
                u_full[index] = u;
                v_full[index] = v;
            }
        }
        let mut truth = Vec::new();
        for object in &self.objects {
            let cx = object.x + object.vx * time - dx;
            let cy = object.y + object.vy * time - dy;
            let (x0, x1) = ((cx - object.rx).floor(), (cx + object.rx).ceil());
            let (y0, y1) = ((cy - object.ry).floor(), (cy + object.ry).ceil());
            let mut drawn = 0usize;
            let total = ((x1 - x0) * (y1 - y0)).max(1.0) as usize;
            for y in y0.max(0.0) as usize..(y1.max(0.0) as usize).min(h) {
                for x in x0.max(0.0) as usize..(x1.max(0.0) as usize).min(w) {
                    if (y as u32) < sea_start[x] {
                        continue;
                    }
                    let (nx, ny) = (
                        (x as f32 + 0.5 - cx) / object.rx,
                        (y as f32 + 0.5 - cy) / object.ry,
                    );
                    let r2 = nx * nx + ny * ny;
                    if r2 > 1.0 {
                        continue;
                    }
                    drawn += 1;
                    let index = y * w + x;
                    let detail = 20.0
                        * (hash(
                            ((x as f32 - cx) * 0.5) as i32,
                            ((y as f32 - cy) * 0.5) as i32,
                            5,
                        ) - 0.5);
                    let (luma, u, v) = if object.category == SWIMMER {
                        if r2 < 0.2 {
                            (60.0 + detail, 120.0, 140.0) // head
                        } else {
                            (object.shade + detail, 90.0, 190.0) // orange life vest
                        }
                    } else if nx > 0.2 && nx < 0.6 && ny.abs() < 0.5 {
                        (70.0 + detail, 128.0, 128.0) // cabin
                    } else {
                        (object.shade + detail, 126.0, 130.0) // hull
                    };
                    y_plane[index] = (exposure * luma).clamp(0.0, 255.0) as u8;
                    u_full[index] = u;
                    v_full[index] = v;
                }
            }
            // Keep objects of which at least half is rendered (the ellipse fills pi/4 of its box).
            if drawn * 2 >= total * 3 / 4 {
                let bx0 = x0.max(0.0);
                let by0 = y0.max(0.0);
                truth.push(Truth {
                    x: bx0,
                    y: by0,
                    w: x1.min(w as f32) - bx0,
                    h: y1.min(h as f32) - by0,
                    category: object.category,
                });
            }
        }
        let mut yuv = y_plane;
        for plane in [&u_full, &v_full] {
            for cy in 0..h / 2 {
                for cx in 0..w / 2 {
                    let at = |x: usize, y: usize| plane[y * w + x];
                    let sum = at(2 * cx, 2 * cy)
                        + at(2 * cx + 1, 2 * cy)
                        + at(2 * cx, 2 * cy + 1)
                        + at(2 * cx + 1, 2 * cy + 1);
                    yuv.push((sum / 4.0).round().clamp(0.0, 255.0) as u8);
                }
            }
        }
        Frame {
            yuv,
            attitude,
            truth,
            sea_start,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> Params {
        Params {
            width: 320,
            height: 180,
            frames: 4,
            ..Params::default()
        }
    }

    #[test]
    fn rendering_is_deterministic() {
        let a = Synth::new(small()).frame(3);
        let b = Synth::new(small()).frame(3);
        assert_eq!(a.yuv, b.yuv);
        assert_eq!(a.truth, b.truth);
        assert_eq!(a.yuv.len(), 320 * 180 * 3 / 2);
    }

    #[test]
    fn the_sky_lies_above_the_library_horizon_and_objects_below_it() {
        let synth = Synth::new(small());
        let frame = synth.frame(0);
        assert!(
            frame.sea_start.iter().all(|&s| s > 0 && s < 180),
            "{:?}",
            &frame.sea_start[..4]
        );
        for t in &frame.truth {
            let column = (t.x + t.w / 2.0) as usize;
            assert!(t.y + t.h > frame.sea_start[column] as f32);
        }
        assert!(!frame.truth.is_empty());
        // Sky is brighter than the sea on average.
        let column = 160;
        let sky = frame.yuv[column] as f32;
        let sea = frame.yuv[179 * 320 + column] as f32;
        assert!(sky > sea + 40.0, "sky {sky} sea {sea}");
    }

    /// Mean luma of a square of `size` pixels centred at (x, y).
    fn mean_luma(frame: &Frame, width: usize, (x, y): (usize, usize), size: usize) -> f32 {
        let mut sum = 0.0;
        for row in y - size / 2..y + size / 2 {
            for column in x - size / 2..x + size / 2 {
                sum += frame.yuv[row * width + column] as f32;
            }
        }
        sum / (size * size) as f32
    }

    fn sunny(azimuth_deg: f32) -> Params {
        Params {
            pitch_deg: -30.0,
            roll_amplitude_deg: 0.0,
            swimmers: 0,
            boats: 0,
            sun: Some(Sun {
                elevation_deg: 30.0,
                azimuth_deg,
                end_azimuth_deg: azimuth_deg,
                wind_m_s: 5.0,
            }),
            ..small()
        }
    }

    #[test]
    fn the_glitter_lies_where_the_water_mirrors_the_sun_and_sparkles_anew_each_frame() {
        // The camera looks 30 degrees down, the sun is 30 degrees up ahead: level water
        // mirrors it at the frame's centre.
        let synth = Synth::new(sunny(0.0));
        let (a, b) = (synth.frame(1), synth.frame(2));
        let centre = mean_luma(&a, 320, (160, 90), 40);
        let rim = mean_luma(&a, 320, (20, 170), 20);
        assert!(centre > rim + 60.0, "centre {centre} rim {rim}");
        let flipped = (60..120)
            .flat_map(|y| (130..190).map(move |x| y * 320 + x))
            .filter(|&i| a.yuv[i].abs_diff(b.yuv[i]) > 100)
            .count();
        assert!(flipped > 200, "{flipped} sparkles changed between frames");
        let (centre_a, centre_b) = (centre, mean_luma(&b, 320, (160, 90), 40));
        assert!(
            (centre_a - centre_b).abs() < 15.0,
            "{centre_a} then {centre_b}"
        );
    }

    #[test]
    fn a_sun_behind_the_camera_puts_no_glitter_on_the_water() {
        // Without glitter the brightest water is the darkened sea with a sparse glint:
        // 0.45 x (78 + 15 of waves + 7 of texture + 3 of grain + 120).
        let brightest = |azimuth_deg: f32| {
            let frame = Synth::new(sunny(azimuth_deg)).frame(1);
            *frame.yuv[..320 * 180].iter().max().unwrap()
        };
        assert!(brightest(180.0) <= 101, "{}", brightest(180.0));
        assert!(brightest(0.0) >= 250, "{}", brightest(0.0));
    }
}
