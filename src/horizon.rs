//! Horizon cutter: from the camera's attitude and focal length, where the sea ends in
//! the image. Exact pinhole projection with the full rotation (pitch and roll; yaw does
//! not matter over open water) and the true dip of the horizon for the altitude,
//! `acos(R / (R + h))`; the line is solved per column, so the Earth's curvature and a
//! camera rolled past 90 degrees are handled too.

use nalgebra::{Matrix3, Vector3};

use crate::attitude::{euler_zyx, CameraPose};

/// Mean Earth radius in metres.
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// The camera's attitude in SI units; NaN in a used field means unknown.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Attitude {
    /// Height of the camera above the water, metres (negative is taken as 0).
    pub altitude_m: f32,
    /// Elevation of the optical axis: 0 = level, negative below the horizon, -pi/2 = nadir.
    pub pitch_rad: f32,
    /// Rotation about the optical axis, positive = image right side down.
    pub roll_rad: f32,
    /// Heading (not used by the cutter).
    pub yaw_rad: f32,
}

impl Attitude {
    /// Whether the fields the cutter needs are known (not NaN).
    pub fn is_known(&self) -> bool {
        !(self.altitude_m.is_nan() || self.pitch_rad.is_nan() || self.roll_rad.is_nan())
    }

    /// The pose of a known attitude: pitch and roll as Z-Y-X angles of the camera's
    /// axes (forward-right-down) against north-east-down, yaw 0 where unknown.
    pub fn pose(&self) -> Option<CameraPose> {
        if !self.is_known() {
            return None;
        }
        let yaw = if self.yaw_rad.is_finite() {
            self.yaw_rad
        } else {
            0.0
        };
        Some(CameraPose {
            camera_to_ned: euler_zyx(self.roll_rad as f64, self.pitch_rad as f64, yaw as f64),
            height_m: (self.altitude_m as f64).max(0.0),
        })
    }

    /// An attitude from SeaDronesSee-style metadata: altitude in metres and gimbal
    /// pitch in degrees, positive downwards (90 = nadir); no roll.
    pub fn from_gimbal_degrees(altitude_m: f32, gimbal_pitch_deg: f32) -> Self {
        Self {
            altitude_m,
            pitch_rad: -gimbal_pitch_deg.to_radians(),
            roll_rad: 0.0,
            yaw_rad: f32::NAN,
        }
    }
}

/// Angle of the horizon below the horizontal for an eye `altitude_m` above a spherical sea.
pub fn dip_angle(altitude_m: f64) -> f64 {
    let h = altitude_m.max(0.0);
    (EARTH_RADIUS_M / (EARTH_RADIUS_M + h))
        .clamp(-1.0, 1.0)
        .acos()
}

/// The horizon for one camera pose: answers, per image column, which rows see sea.
#[derive(Clone, Copy, Debug)]
pub struct Horizon {
    /// Camera-to-world rotation (world: x forward, y left, z up).
    rotation: Matrix3<f64>,
    focal_px: f64,
    cx: f64,
    cy: f64,
    sin_dip: f64,
}

impl Horizon {
    /// The horizon of a `width x height` pinhole camera with focal length `focal_px`
    /// (principal point at the centre), or `None` if the attitude is unknown.
    pub fn new(attitude: &Attitude, focal_px: f64, width: f64, height: f64) -> Option<Self> {
        Self::from_pose(&attitude.pose()?, focal_px, width, height)
    }

    /// The horizon of a camera in `pose` (its full rotation: no Euler angles, so a
    /// camera looking straight down is exact), or `None` without a focal length.
    pub fn from_pose(pose: &CameraPose, focal_px: f64, width: f64, height: f64) -> Option<Self> {
        if focal_px.is_nan() || focal_px <= 0.0 {
            return None;
        }
        // Pixel ray (right, down, along the axis) to the camera's forward-right-down
        // axes, then to north-east-down, then to this module's world (x forward =
        // north, y left = west, z up).
        let pixel_to_camera = Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        let ned_to_world = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
        let camera_to_ned = pose.camera_to_ned.to_rotation_matrix();
        let rotation = ned_to_world * camera_to_ned.matrix() * pixel_to_camera;
        Some(Self {
            rotation,
            focal_px,
            cx: width / 2.0,
            cy: height / 2.0,
            sin_dip: dip_angle(pose.height_m).sin(),
        })
    }

    /// Whether the ray through pixel (x, y) meets the sea.
    pub fn sees_sea(&self, x: f64, y: f64) -> bool {
        let ray = self.rotation * Vector3::new(x - self.cx, y - self.cy, self.focal_px);
        ray.z < -self.sin_dip * ray.norm()
    }

    /// Rows where column `x` crosses the horizon (at most two, sorted; NaN when absent).
    pub fn crossings(&self, x: f64) -> [f64; 2] {
        // Ray(t) = p + t d with t = y - cy; horizon: ray.z = -sin_dip * |ray|.
        let p = self.rotation * Vector3::new(x - self.cx, 0.0, self.focal_px);
        let d = self.rotation * Vector3::new(0.0, 1.0, 0.0);
        let s2 = self.sin_dip * self.sin_dip;
        let a = d.z * d.z - s2;
        let b = 2.0 * (p.z * d.z - s2 * p.dot(&d));
        let c = p.z * p.z - s2 * p.norm_squared();
        let mut roots = [f64::NAN; 2];
        if a.abs() < 1e-12 {
            if b.abs() > 1e-12 {
                roots[0] = -c / b;
            }
        } else {
            let disc = b * b - 4.0 * a * c;
            // A double root (the dip is 0 at sea level) may round slightly negative.
            if disc >= -1e-12 * b * b {
                let sq = disc.max(0.0).sqrt();
                // Numerically stable pair of roots.
                let q = -0.5 * (b + b.signum() * sq);
                roots = [q / a, if q != 0.0 { c / q } else { f64::NAN }];
            }
        }
        let mut valid = [f64::NAN; 2];
        let mut count = 0;
        for t in roots {
            // Squaring admits the mirrored branch (ray.z = +sin_dip |ray|): drop it.
            let tolerance = 1e-9 * (p.norm() + t.abs());
            if t.is_finite() && p.z + t * d.z <= tolerance {
                valid[count] = t + self.cy;
                count += 1;
            }
        }
        if count == 2 && valid[0] > valid[1] {
            valid.swap(0, 1);
        }
        valid
    }

    /// The horizon row at column `x` nearest the image centre, if the column crosses it.
    pub fn row_at(&self, x: f64) -> Option<f64> {
        let [first, second] = self.crossings(x);
        match (first.is_nan(), second.is_nan()) {
            (true, true) => None,
            (false, true) => Some(first),
            (true, false) => Some(second),
            _ => Some(if (first - self.cy).abs() <= (second - self.cy).abs() {
                first
            } else {
                second
            }),
        }
    }

    /// The rows `[start, end)` of column `x` (within `0..height`) that see sea, with
    /// `margin` rows more cut at every horizon crossing; the hull of all sea rows.
    pub fn sea_rows(&self, x: f64, height: f64, margin: f64) -> (f64, f64) {
        let crossings = self.crossings(x);
        let mut edges = [0.0, height, height, height];
        let mut count = 1;
        for row in crossings {
            if row.is_finite() && row > 0.0 && row < height {
                edges[count] = row;
                count += 1;
            }
        }
        edges[count] = height;
        let (mut start, mut end) = (f64::INFINITY, f64::NEG_INFINITY);
        for segment in 0..count {
            let (top, bottom) = (edges[segment], edges[segment + 1]);
            if bottom <= top || !self.sees_sea(x, 0.5 * (top + bottom)) {
                continue;
            }
            // Edges that are horizon crossings (not the image border) get the margin.
            let top = if segment > 0 { top + margin } else { top };
            let bottom = if segment + 1 < count {
                bottom - margin
            } else {
                bottom
            };
            start = start.min(top);
            end = end.max(bottom);
        }
        if start < end {
            (start.max(0.0), end.min(height))
        } else {
            (0.0, 0.0)
        }
    }
}

/// Per analysis column, the analysis rows `[start, end)` that lie wholly on the sea side
/// of the horizon (with the margin); everything else is sky and gets no error.
pub struct SeaMask {
    /// First sea row per analysis column.
    pub start: Vec<u32>,
    /// One past the last sea row per analysis column.
    pub end: Vec<u32>,
    /// Whether the last frame had a known horizon (else every row is sea).
    pub active: bool,
    /// Horizon row at x = 0 and x = width, input pixels (NaN when unknown).
    pub line: (f32, f32),
}

impl SeaMask {
    /// Reserves the per-column bounds for `analysis_width` columns.
    pub fn new(analysis_width: usize, analysis_height: usize) -> crate::error::Result<Self> {
        let mut mask = Self {
            start: crate::error::try_alloc(analysis_width, "sea mask")?,
            end: crate::error::try_alloc(analysis_width, "sea mask")?,
            active: false,
            line: (f32::NAN, f32::NAN),
        };
        mask.end.fill(analysis_height as u32);
        Ok(mask)
    }

    /// Recomputes the mask for a frame: `horizon` in input pixels (`None` = cutter off),
    /// `downscale` input pixels per analysis pixel.
    pub fn update(
        &mut self,
        horizon: Option<&Horizon>,
        input_width: f64,
        input_height: f64,
        downscale: usize,
        margin_px: f64,
    ) {
        let rows = (input_height as usize / downscale) as u32;
        let Some(horizon) = horizon else {
            self.active = false;
            self.line = (f32::NAN, f32::NAN);
            self.start.fill(0);
            self.end.fill(rows);
            return;
        };
        self.active = true;
        let nan = f64::NAN;
        self.line = (
            horizon.row_at(0.0).unwrap_or(nan) as f32,
            horizon.row_at(input_width).unwrap_or(nan) as f32,
        );
        let d = downscale as f64;
        // Column x covers input columns [x d, (x + 1) d): keep rows that are sea at both edges.
        let mut left = horizon.sea_rows(0.0, input_height, margin_px);
        for (x, (start, end)) in self.start.iter_mut().zip(&mut self.end).enumerate() {
            let right = horizon.sea_rows(((x + 1) * downscale) as f64, input_height, margin_px);
            let top = left.0.max(right.0);
            let bottom = left.1.min(right.1);
            let first = (top / d).ceil().clamp(0.0, rows as f64) as u32;
            let last = (bottom / d).floor().clamp(0.0, rows as f64) as u32;
            (*start, *end) = if first < last { (first, last) } else { (0, 0) };
            left = right;
        }
    }

    /// Zeroes every pixel of `map` (analysis resolution, row-major) outside the sea rows.
    pub fn apply(&self, map: &mut [f32], analysis_width: usize) {
        self.fill_sky(map, analysis_width, 0.0);
    }

    /// Sets every pixel of `map` outside the sea rows to `value`.
    pub fn fill_sky(&self, map: &mut [f32], analysis_width: usize, value: f32) {
        if !self.active {
            return;
        }
        let rows = map.len() / analysis_width;
        for (x, (&start, &end)) in self.start.iter().zip(&self.end).enumerate() {
            for y in (0..start as usize).chain(end as usize..rows) {
                map[y * analysis_width + x] = value;
            }
        }
    }
}

/// The sea masks of the last few frames. A detector compares the newest frame with
/// earlier ones, so where the horizon moved, sea that an earlier frame saw as sky
/// differs from it by the full sky-sea contrast. The detector's error map is therefore
/// masked with the union of the skies of every frame it compared.
pub struct SkyHistory {
    starts: Vec<u32>,
    ends: Vec<u32>,
    width: usize,
    depth: usize,
    filled: usize,
    next: usize,
}

impl SkyHistory {
    /// Reserves the masks of `depth` frames of `analysis_width` columns.
    pub fn new(analysis_width: usize, depth: usize) -> crate::error::Result<Self> {
        let depth = depth.max(1);
        Ok(Self {
            starts: crate::error::try_alloc(analysis_width * depth, "sky history")?,
            ends: crate::error::try_alloc(analysis_width * depth, "sky history")?,
            width: analysis_width,
            depth,
            filled: 0,
            next: 0,
        })
    }

    /// Records the newest frame's mask (an inactive mask counts as all sea).
    pub fn push(&mut self, mask: &SeaMask, analysis_height: usize) {
        let range = self.next * self.width..(self.next + 1) * self.width;
        if mask.active {
            self.starts[range.clone()].copy_from_slice(&mask.start);
            self.ends[range].copy_from_slice(&mask.end);
        } else {
            self.starts[range.clone()].fill(0);
            self.ends[range].fill(analysis_height as u32);
        }
        self.next = (self.next + 1) % self.depth;
        self.filled = (self.filled + 1).min(self.depth);
    }

    /// Zeroes every pixel of `map` that any recorded frame saw as sky.
    pub fn apply_union(&self, map: &mut [f32]) {
        let rows = map.len() / self.width;
        for x in 0..self.width {
            let mut start = 0u32;
            let mut end = rows as u32;
            for slot in 0..self.filled {
                start = start.max(self.starts[slot * self.width + x]);
                end = end.min(self.ends[slot * self.width + x]);
            }
            let end = end.max(start);
            for y in (0..start as usize).chain(end as usize..rows) {
                map[y * self.width + x] = 0.0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: f64 = 3840.0;
    const H: f64 = 2160.0;
    /// Focal length implied by the paper's "1 degree = about 40 px at 16 degrees" in 4K.
    const F: f64 = 2100.0;

    fn attitude(altitude_m: f32, pitch_deg: f32, roll_deg: f32) -> Attitude {
        Attitude {
            altitude_m,
            pitch_rad: pitch_deg.to_radians(),
            roll_rad: roll_deg.to_radians(),
            yaw_rad: f32::NAN,
        }
    }

    fn centre_row(a: &Attitude) -> f64 {
        Horizon::new(a, F, W, H).unwrap().row_at(W / 2.0).unwrap()
    }

    #[test]
    fn level_camera_at_sea_level_sees_the_horizon_through_the_centre() {
        let horizon = Horizon::new(&attitude(0.0, 0.0, 0.0), F, W, H).unwrap();
        for x in [0.0, 1000.0, W] {
            assert!((horizon.row_at(x).unwrap() - H / 2.0).abs() < 1e-6);
        }
        assert!(horizon.sees_sea(W / 2.0, H / 2.0 + 10.0));
        assert!(!horizon.sees_sea(W / 2.0, H / 2.0 - 10.0));
    }

    #[test]
    fn pitching_down_moves_the_horizon_up_by_f_tan_pitch() {
        for pitch in [-5.0f32, -16.0, -40.0] {
            let row = centre_row(&attitude(0.0, pitch, 0.0));
            let expected = H / 2.0 - F * (-(pitch as f64)).to_radians().tan();
            assert!(
                (row - expected).abs() < 1e-3,
                "{pitch}: {row} vs {expected}"
            );
        }
    }

    #[test]
    fn altitude_lowers_the_horizon_by_the_dip() {
        let row = centre_row(&attitude(130.0, 0.0, 0.0));
        let dip = dip_angle(130.0);
        assert!((row - (H / 2.0 + F * dip.tan())).abs() < 1e-6);
        // About 0.37 degrees at 130 m.
        assert!(
            (dip.to_degrees() - 0.366).abs() < 0.01,
            "{}",
            dip.to_degrees()
        );
    }

    #[test]
    fn paper_sensitivity_one_degree_of_pitch_is_about_40_px_in_4k() {
        let a = centre_row(&attitude(130.0, -16.0, 0.0));
        let b = centre_row(&attitude(130.0, -17.0, 0.0));
        let shift = (a - b).abs();
        assert!((35.0..45.0).contains(&shift), "shift {shift}");
    }

    #[test]
    fn paper_sensitivity_ten_metres_of_altitude_is_about_1_px() {
        for h in [30.0f32, 130.0, 290.0] {
            let a = centre_row(&attitude(h, -16.0, 0.0));
            let b = centre_row(&attitude(h + 10.0, -16.0, 0.0));
            let shift = (a - b).abs();
            assert!((0.2..2.0).contains(&shift), "h {h}: shift {shift}");
        }
    }

    #[test]
    fn roll_tilts_the_line_right_side_up() {
        let roll = 10.0f32;
        let horizon = Horizon::new(&attitude(0.0, 0.0, roll), F, W, H).unwrap();
        let left = horizon.row_at(0.0).unwrap();
        let right = horizon.row_at(W).unwrap();
        let expected = (roll as f64).to_radians().tan() * W / 2.0;
        assert!((left - (H / 2.0 + expected)).abs() < 1e-3, "{left}");
        assert!((right - (H / 2.0 - expected)).abs() < 1e-3, "{right}");
    }

    #[test]
    fn crossings_match_brute_force_on_synthetic_cameras() {
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..200 {
            let a = attitude(
                (next() * 500.0) as f32,
                (next() * 100.0 - 80.0) as f32,
                (next() * 60.0 - 30.0) as f32,
            );
            let (w, h, f) = (1920.0, 1080.0, 800.0 + next() * 2000.0);
            let horizon = Horizon::new(&a, f, w, h).unwrap();
            for x in [0.0, 500.0, 1919.0] {
                let (start, end) = horizon.sea_rows(x, h, 0.0);
                // Every row is sky above start and sea within [start, end).
                for y in (0..1080).step_by(7) {
                    let y = y as f64 + 0.5;
                    let sea = horizon.sees_sea(x, y);
                    if y < start - 1e-6 || y >= end + 1e-6 {
                        assert!(!sea, "{a:?} x {x} y {y} start {start}");
                    } else if y > start + 1e-6 && y < end - 1e-6 {
                        assert!(sea, "{a:?} x {x} y {y} start {start}");
                    }
                }
            }
        }
    }

    #[test]
    fn upside_down_camera_sees_sea_at_the_top() {
        let horizon = Horizon::new(&attitude(50.0, -10.0, 180.0), F, W, H).unwrap();
        let (start, end) = horizon.sea_rows(W / 2.0, H, 0.0);
        assert_eq!(start, 0.0);
        assert!(end > 0.0 && end < H, "{end}");
        assert!(horizon.sees_sea(W / 2.0, 1.0));
    }

    #[test]
    fn a_pose_looking_straight_down_sees_sea_everywhere_whatever_its_heading() {
        for yaw_deg in [0.0f64, 37.0, 180.0] {
            let pose = CameraPose {
                camera_to_ned: euler_zyx(0.0, -core::f64::consts::FRAC_PI_2, yaw_deg.to_radians()),
                height_m: 80.0,
            };
            let horizon = Horizon::from_pose(&pose, F, W, H).unwrap();
            for (x, y) in [(0.0, 0.0), (W, 0.0), (W / 2.0, H / 2.0), (0.0, H), (W, H)] {
                assert!(horizon.sees_sea(x, y), "yaw {yaw_deg}: ({x}, {y})");
            }
            assert_eq!(horizon.sea_rows(W / 2.0, H, 0.0), (0.0, H));
        }
    }

    #[test]
    fn the_pose_of_an_attitude_gives_its_horizon_and_the_heading_does_not_move_it() {
        let a = attitude(30.0, -12.0, 20.0);
        let line = |h: &Horizon| (h.row_at(0.0).unwrap(), h.row_at(W).unwrap());
        let from_attitude = Horizon::new(&a, F, W, H).unwrap();
        let mut turned = a;
        turned.yaw_rad = 2.0;
        let from_turned = Horizon::new(&turned, F, W, H).unwrap();
        let (l1, r1) = line(&from_attitude);
        let (l2, r2) = line(&from_turned);
        assert!((l1 - l2).abs() < 1e-6 && (r1 - r2).abs() < 1e-6);
        // Roll 20 degrees: the line's slope is tan(20 degrees), right side up.
        assert!(((l1 - r1) / W - 20f64.to_radians().tan()).abs() < 1e-3);
    }

    #[test]
    fn unknown_attitude_or_focal_length_turns_the_cutter_off() {
        assert!(Horizon::new(&attitude(f32::NAN, 0.0, 0.0), F, W, H).is_none());
        assert!(Horizon::new(&attitude(10.0, f32::NAN, 0.0), F, W, H).is_none());
        assert!(Horizon::new(&attitude(10.0, 0.0, 0.0), 0.0, W, H).is_none());
        let mut known = attitude(10.0, 0.0, 0.0);
        known.yaw_rad = f32::NAN;
        assert!(Horizon::new(&known, F, W, H).is_some());
    }

    #[test]
    fn sea_mask_zeroes_sky_with_margin() {
        // 40x20 input, downscale 2 -> 20x10 analysis; horizon through the centre row 10.
        let horizon = Horizon::new(&attitude(0.0, 0.0, 0.0), 30.0, 40.0, 20.0).unwrap();
        let mut mask = SeaMask::new(20, 10).unwrap();
        mask.update(Some(&horizon), 40.0, 20.0, 2, 0.0);
        assert!(mask.start.iter().all(|&s| s == 5), "{:?}", mask.start);
        mask.update(Some(&horizon), 40.0, 20.0, 2, 3.0);
        assert!(mask.start.iter().all(|&s| s == 7), "{:?}", mask.start);
        let mut map = vec![1.0f32; 200];
        mask.apply(&mut map, 20);
        assert!(map[..140].iter().all(|&v| v == 0.0));
        assert!(map[140..].iter().all(|&v| v == 1.0));
        assert_eq!(mask.line, (10.0, 10.0));
        mask.update(None, 40.0, 20.0, 2, 0.0);
        assert!(!mask.active && mask.start.iter().all(|&s| s == 0));
    }

    #[test]
    fn sky_history_masks_the_union_of_recent_skies() {
        let level = |pitch_deg: f32| {
            Horizon::new(&attitude(0.0, pitch_deg, 0.0), 30.0, 40.0, 20.0).unwrap()
        };
        let mut mask = SeaMask::new(40, 20).unwrap();
        let mut history = SkyHistory::new(40, 2).unwrap();
        // Horizon at row 10, then lower (camera pitched up) at about row 13.
        mask.update(Some(&level(0.0)), 40.0, 20.0, 1, 0.0);
        history.push(&mask, 20);
        mask.update(Some(&level(5.7)), 40.0, 20.0, 1, 0.0);
        history.push(&mask, 20);
        let mut map = vec![1.0f32; 800];
        history.apply_union(&mut map);
        let first_sea_row = (0..20).find(|&y| map[y * 40] == 1.0).unwrap();
        assert_eq!(first_sea_row, mask.start[0] as usize);
        // The older, higher horizon drops out of a history of two.
        mask.update(Some(&level(0.0)), 40.0, 20.0, 1, 0.0);
        history.push(&mask, 20);
        mask.update(Some(&level(0.0)), 40.0, 20.0, 1, 0.0);
        history.push(&mask, 20);
        let mut map = vec![1.0f32; 800];
        history.apply_union(&mut map);
        assert_eq!((0..20).find(|&y| map[y * 40] == 1.0).unwrap(), 10);
        // Frames without attitude add no sky.
        mask.update(None, 40.0, 20.0, 1, 0.0);
        history.push(&mask, 20);
        history.push(&mask, 20);
        let mut map = vec![1.0f32; 800];
        history.apply_union(&mut map);
        assert!(map.iter().all(|&v| v == 1.0));
    }
}
