//! Attitude stream: the camera's orientation as an aircraft sends it, on its own clock.
//!
//! A sample holds a time in the frames' clock, the camera's orientation as a unit
//! quaternion and its height above the water. Samples go into a fixed ring reserved
//! with the pipeline; each frame's attitude is interpolated to its time (slerp for the
//! orientation, linear for the height), extrapolated at most
//! [`crate::Config::attitude_extrapolation_us`] past the samples from the rate of the
//! two nearest, and unknown (the horizon cutter off) otherwise. The adapters turn what
//! aircraft send into samples: MAVLink `ATTITUDE` with a fixed mount or
//! `GIMBAL_DEVICE_ATTITUDE_STATUS`, DJI Payload SDK gimbal angles, and MISB ST 0601 KLV
//! packets ([`klv`]). The full rotation is kept throughout, so a camera looking
//! straight down (where Euler angles lock) and a rolled vehicle with a pitched gimbal
//! (where adding Euler angles is wrong) are exact.
//!
//! Axes. Camera: x along the optical axis, y to the image's right, z to its bottom (the
//! aircraft body convention, forward-right-down). Local level frame: north, east, down
//! (NED). A sample's quaternion `[w, x, y, z]` rotates camera axes into NED: the
//! identity is a level camera looking north.

pub mod klv;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::error;
use crate::error::Result;

/// Samples the stream keeps (the newest; older ones are dropped as new ones come).
pub const STREAM_CAPACITY: usize = 64;
/// Widest gap between two samples that a frame between them is interpolated across.
pub const MAX_INTERPOLATION_GAP_US: i64 = 1_000_000;
/// How far a sample may lie ahead of the newest sample or frame: later ones are taken
/// for a clock error and refused.
pub const MAX_SAMPLE_LEAD_US: i64 = 10_000_000;
/// How far a sample's quaternion may be from unit length (its norm from 1).
pub const UNIT_TOLERANCE: f32 = 1e-3;

/// One attitude sample: when, which way the camera looks, how high it is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeSample {
    /// Time in the frames' clock (the frames' `timestamp_us`), microseconds.
    pub pts_us: i64,
    /// Camera axes to NED as a unit quaternion `[w, x, y, z]` (module documentation).
    pub orientation: [f32; 4],
    /// Height of the camera above the water, metres (negative is taken as 0).
    pub height_m: f32,
}

/// The camera's pose for one frame: its rotation and its height above the water.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraPose {
    /// Camera axes to NED.
    pub camera_to_ned: UnitQuaternion<f64>,
    /// Height above the water, metres (at least 0).
    pub height_m: f64,
}

impl CameraPose {
    /// The pose of a checked sample.
    fn of(sample: &AttitudeSample) -> Self {
        let [w, x, y, z] = sample.orientation.map(f64::from);
        Self {
            camera_to_ned: UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
            height_m: (sample.height_m as f64).max(0.0),
        }
    }

    /// The pose `fraction` of the way from `self` to `other` along the shortest
    /// rotation (any fraction: below 0 and above 1 extrapolate).
    fn towards(&self, other: &CameraPose, fraction: f64) -> Self {
        let mut step = self.camera_to_ned.inverse() * other.camera_to_ned;
        if step.w < 0.0 {
            step = UnitQuaternion::new_unchecked(-step.into_inner());
        }
        Self {
            camera_to_ned: self.camera_to_ned
                * UnitQuaternion::from_scaled_axis(step.scaled_axis() * fraction),
            height_m: (self.height_m + (other.height_m - self.height_m) * fraction).max(0.0),
        }
    }
}

/// Where a frame's attitude came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AttitudeSource {
    /// None: no attitude with the frame and no samples in the stream.
    None,
    /// The attitude passed with the frame.
    Frame,
    /// Interpolated between two samples (or one at the frame's time).
    Interpolated,
    /// Extrapolated past the first or last sample, within the limit.
    Extrapolated,
    /// The stream has samples, but none near enough: no attitude for the frame.
    Stale,
}

/// A frame's attitude: its pose (if known), where it came from, how old it is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameAttitude {
    /// The pose, `None` when unknown.
    pub pose: Option<CameraPose>,
    /// Where it came from.
    pub source: AttitudeSource,
    /// Time from the frame to the nearest sample used, microseconds (0 for the
    /// frame's own attitude, -1 when there is none).
    pub age_us: i64,
}

impl FrameAttitude {
    /// No attitude, for the reason `source`.
    fn unknown(source: AttitudeSource, age_us: i64) -> Self {
        Self {
            pose: None,
            source,
            age_us,
        }
    }
}

/// The ring of samples, reserved with the pipeline (a fixed array: pushing never
/// allocates).
#[derive(Clone, Debug)]
pub struct AttitudeStream {
    samples: [AttitudeSample; STREAM_CAPACITY],
    /// Index of the oldest sample.
    first: usize,
    len: usize,
    extrapolation_us: i64,
    /// The newest frame's time, once a frame was pushed.
    newest_frame_us: Option<i64>,
}

impl AttitudeStream {
    /// An empty stream that extrapolates at most `extrapolation_us`.
    pub fn new(extrapolation_us: u32) -> Self {
        Self {
            samples: [AttitudeSample {
                pts_us: 0,
                orientation: [1.0, 0.0, 0.0, 0.0],
                height_m: 0.0,
            }; STREAM_CAPACITY],
            first: 0,
            len: 0,
            extrapolation_us: extrapolation_us as i64,
            newest_frame_us: None,
        }
    }

    fn get(&self, index: usize) -> &AttitudeSample {
        &self.samples[(self.first + index) % STREAM_CAPACITY]
    }

    /// Adds a sample after checking it; a refused sample leaves the stream as it was.
    pub fn push(&mut self, sample: &AttitudeSample) -> Result<()> {
        check_sample(sample)?;
        if self.len > 0 {
            let newest = self.get(self.len - 1).pts_us;
            if sample.pts_us == newest {
                return Err(error!(
                    InvalidArgument,
                    "attitude sample at {} us repeats the newest sample's time", sample.pts_us
                ));
            }
            if sample.pts_us < newest {
                return Err(error!(
                    InvalidArgument,
                    "attitude sample at {} us is older than the newest sample ({newest} us); \
                     samples must come in time order",
                    sample.pts_us
                ));
            }
        }
        let newest = match (self.len, self.newest_frame_us) {
            (0, frame) => frame,
            (len, frame) => Some(self.get(len - 1).pts_us.max(frame.unwrap_or(i64::MIN))),
        };
        if let Some(newest) = newest {
            if sample.pts_us.saturating_sub(newest) > MAX_SAMPLE_LEAD_US {
                return Err(error!(
                    InvalidArgument,
                    "attitude sample at {} us lies more than {} s ahead of the newest sample \
                     or frame ({newest} us): a clock error?",
                    sample.pts_us,
                    MAX_SAMPLE_LEAD_US / 1_000_000
                ));
            }
        }
        let slot = (self.first + self.len) % STREAM_CAPACITY;
        self.samples[slot] = *sample;
        if self.len == STREAM_CAPACITY {
            self.first = (self.first + 1) % STREAM_CAPACITY;
        } else {
            self.len += 1;
        }
        Ok(())
    }

    /// Notes that a frame at `pts_us` was taken (for the far-future check).
    pub fn note_frame(&mut self, pts_us: i64) {
        self.newest_frame_us = Some(self.newest_frame_us.map_or(pts_us, |t| t.max(pts_us)));
    }

    /// The attitude at `pts_us` from the samples.
    pub fn at(&self, pts_us: i64) -> FrameAttitude {
        if self.len == 0 {
            return FrameAttitude::unknown(AttitudeSource::None, -1);
        }
        // The newest sample at or before the frame.
        let before = (0..self.len).rev().find(|&i| self.get(i).pts_us <= pts_us);
        let pose = |i: usize| CameraPose::of(self.get(i));
        let time = |i: usize| self.get(i).pts_us;
        let limit = self.extrapolation_us;
        match before {
            Some(i) if time(i) == pts_us => FrameAttitude {
                pose: Some(pose(i)),
                source: AttitudeSource::Interpolated,
                age_us: 0,
            },
            Some(i) if i + 1 < self.len => {
                let (t0, t1) = (time(i), time(i + 1));
                let age = (pts_us - t0).min(t1 - pts_us);
                if t1 - t0 > MAX_INTERPOLATION_GAP_US {
                    return FrameAttitude::unknown(AttitudeSource::Stale, age);
                }
                let fraction = (pts_us - t0) as f64 / (t1 - t0) as f64;
                FrameAttitude {
                    pose: Some(pose(i).towards(&pose(i + 1), fraction)),
                    source: AttitudeSource::Interpolated,
                    age_us: age,
                }
            }
            // After the newest sample, or before the oldest.
            newest_or_none => {
                let (near, next) = match newest_or_none {
                    Some(i) => (i, i.checked_sub(1)),
                    None => (0, (self.len > 1).then_some(1)),
                };
                let age = (pts_us - time(near)).abs();
                if age > limit {
                    return FrameAttitude::unknown(AttitudeSource::Stale, age);
                }
                let pose = match next {
                    Some(j) if (time(near) - time(j)).abs() <= MAX_INTERPOLATION_GAP_US => {
                        // At most one sample interval ahead of the nearest sample.
                        let interval = (time(near) - time(j)).abs() as f64;
                        let beyond = (age as f64 / interval).min(1.0);
                        pose(j).towards(&pose(near), 1.0 + beyond)
                    }
                    _ => pose(near),
                };
                FrameAttitude {
                    pose: Some(pose),
                    source: AttitudeSource::Extrapolated,
                    age_us: age,
                }
            }
        }
    }
}

/// The checks of a sample: finite numbers, a unit quaternion.
fn check_sample(sample: &AttitudeSample) -> Result<()> {
    let [w, x, y, z] = sample.orientation;
    if !sample.height_m.is_finite() || sample.orientation.iter().any(|v| !v.is_finite()) {
        return Err(error!(
            InvalidArgument,
            "attitude sample at {} us holds a NaN or infinite value (orientation \
             [{w}, {x}, {y}, {z}], height {} m)",
            sample.pts_us,
            sample.height_m
        ));
    }
    let norm = (w * w + x * x + y * y + z * z).sqrt();
    if (norm - 1.0).abs() > UNIT_TOLERANCE {
        return Err(error!(
            InvalidArgument,
            "attitude sample at {} us: the orientation [{w}, {x}, {y}, {z}] has norm {norm}, \
             not 1",
            sample.pts_us
        ));
    }
    Ok(())
}

/// A sample from a rotation, with its checks.
fn sample_of(pts_us: i64, rotation: UnitQuaternion<f64>, height_m: f32) -> Result<AttitudeSample> {
    let q = rotation.into_inner();
    let sample = AttitudeSample {
        pts_us,
        orientation: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        height_m,
    };
    check_sample(&sample)?;
    Ok(sample)
}

/// Z-Y-X Euler angles (yaw, then pitch, then roll; aerospace order) as a rotation.
pub fn euler_zyx(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(roll_rad, pitch_rad, yaw_rad)
}

/// A rotation from a `[w, x, y, z]` quaternion that must be of unit length.
fn unit(name: &str, q: [f32; 4]) -> Result<UnitQuaternion<f64>> {
    let [w, x, y, z] = q;
    let norm = (w * w + x * x + y * y + z * z).sqrt();
    if !norm.is_finite() || (norm - 1.0).abs() > UNIT_TOLERANCE {
        return Err(error!(
            InvalidArgument,
            "{name} [{w}, {x}, {y}, {z}] is not a finite unit quaternion (norm {norm})"
        ));
    }
    let [w, x, y, z] = q.map(f64::from);
    Ok(UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)))
}

fn finite(name: &str, values: &[f32]) -> Result<()> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(error!(
            InvalidArgument,
            "{name} holds a NaN or infinite value: {values:?}"
        ))
    }
}

/// A sample from the vehicle's attitude (MAVLink `ATTITUDE`: roll, pitch, yaw in
/// radians, Z-Y-X, NED, pitch positive nose-up) and the camera's fixed mount (camera
/// axes to the vehicle's forward-right-down body axes; `None`: looking along the
/// nose).
pub fn from_vehicle_attitude(
    pts_us: i64,
    roll_rad: f32,
    pitch_rad: f32,
    yaw_rad: f32,
    mount: Option<[f32; 4]>,
    height_m: f32,
) -> Result<AttitudeSample> {
    finite(
        "vehicle attitude",
        &[roll_rad, pitch_rad, yaw_rad, height_m],
    )?;
    let vehicle = euler_zyx(roll_rad as f64, pitch_rad as f64, yaw_rad as f64);
    let mount = match mount {
        Some(q) => unit("mount rotation", q)?,
        None => UnitQuaternion::identity(),
    };
    sample_of(pts_us, vehicle * mount, height_m)
}

/// MAVLink `GIMBAL_DEVICE_FLAGS_YAW_LOCK`: yaw fixed to north (the older flag that
/// means the earth frame).
pub const GIMBAL_FLAG_YAW_LOCK: u32 = 16;
/// MAVLink `GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME`.
pub const GIMBAL_FLAG_YAW_IN_VEHICLE_FRAME: u32 = 32;
/// MAVLink `GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME`.
pub const GIMBAL_FLAG_YAW_IN_EARTH_FRAME: u32 = 64;

/// A sample from MAVLink `GIMBAL_DEVICE_ATTITUDE_STATUS`: `q` (w, x, y, z) is the
/// camera's orientation with roll and pitch against the horizon and yaw either against
/// north (`flags` has `YAW_IN_EARTH_FRAME`, or `YAW_LOCK` without `YAW_IN_VEHICLE_FRAME`)
/// or against the vehicle's heading (otherwise), which `vehicle_yaw_rad` (MAVLink
/// `ATTITUDE.yaw`) then adds.
pub fn from_gimbal_device(
    pts_us: i64,
    q: [f32; 4],
    flags: u32,
    vehicle_yaw_rad: f32,
    height_m: f32,
) -> Result<AttitudeSample> {
    finite("gimbal sample", &[height_m])?;
    let gimbal = unit("gimbal quaternion", q)?;
    let earth_frame = flags & GIMBAL_FLAG_YAW_IN_EARTH_FRAME != 0
        || (flags & GIMBAL_FLAG_YAW_LOCK != 0 && flags & GIMBAL_FLAG_YAW_IN_VEHICLE_FRAME == 0);
    let rotation = if earth_frame {
        gimbal
    } else {
        finite("vehicle yaw", &[vehicle_yaw_rad])?;
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), vehicle_yaw_rad as f64) * gimbal
    };
    sample_of(pts_us, rotation, height_m)
}

/// A sample from DJI Payload SDK gimbal angles (`DJI_FC_SUBSCRIPTION_TOPIC_GIMBAL_ANGLES`:
/// x = pitch, y = roll, z = yaw, degrees, against the ground frame, Z-Y-X).
pub fn from_dji_gimbal(
    pts_us: i64,
    x_pitch_deg: f32,
    y_roll_deg: f32,
    z_yaw_deg: f32,
    height_m: f32,
) -> Result<AttitudeSample> {
    finite(
        "DJI gimbal angles",
        &[x_pitch_deg, y_roll_deg, z_yaw_deg, height_m],
    )?;
    let rotation = euler_zyx(
        (y_roll_deg as f64).to_radians(),
        (x_pitch_deg as f64).to_radians(),
        (z_yaw_deg as f64).to_radians(),
    );
    sample_of(pts_us, rotation, height_m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::ErrorKind;
    use core::f64::consts::FRAC_PI_2;

    fn sample(pts_us: i64, pitch_deg: f64, height_m: f32) -> AttitudeSample {
        sample_of(
            pts_us,
            euler_zyx(0.0, pitch_deg.to_radians(), 0.0),
            height_m,
        )
        .unwrap()
    }

    /// The optical axis of a sample in NED.
    fn axis(sample: &AttitudeSample) -> Vector3<f64> {
        CameraPose::of(sample).camera_to_ned * Vector3::x()
    }

    fn pitch_deg(pose: &CameraPose) -> f64 {
        let forward = pose.camera_to_ned * Vector3::x();
        (-forward.z).asin().to_degrees()
    }

    #[test]
    fn frames_between_samples_are_interpolated_and_beyond_them_extrapolated_within_the_limit() {
        let mut stream = AttitudeStream::new(100_000);
        assert_eq!(stream.at(0).source, AttitudeSource::None);
        stream.push(&sample(1_000_000, -10.0, 50.0)).unwrap();
        stream.push(&sample(1_100_000, -20.0, 60.0)).unwrap();
        let middle = stream.at(1_025_000);
        assert_eq!(middle.source, AttitudeSource::Interpolated);
        assert_eq!(middle.age_us, 25_000);
        let pose = middle.pose.unwrap();
        assert!((pitch_deg(&pose) + 12.5).abs() < 1e-6);
        assert!((pose.height_m - 52.5).abs() < 1e-9);
        // 50 ms after the last sample: half an interval further at the same rate.
        let ahead = stream.at(1_150_000);
        assert_eq!(ahead.source, AttitudeSource::Extrapolated);
        assert!((pitch_deg(&ahead.pose.unwrap()) + 25.0).abs() < 1e-6);
        // Before the first sample, mirrored.
        let early = stream.at(950_000);
        assert_eq!(early.source, AttitudeSource::Extrapolated);
        assert!((pitch_deg(&early.pose.unwrap()) + 5.0).abs() < 1e-6);
        // Past the limit: stale, no pose.
        let late = stream.at(1_200_001);
        assert_eq!(late.source, AttitudeSource::Stale);
        assert_eq!(late.pose, None);
        assert_eq!(late.age_us, 100_001);
        // Interpolate only.
        let mut strict = AttitudeStream::new(0);
        strict.push(&sample(0, -10.0, 50.0)).unwrap();
        strict.push(&sample(40_000, -10.0, 50.0)).unwrap();
        assert_eq!(strict.at(40_001).source, AttitudeSource::Stale);
        assert_eq!(strict.at(40_000).source, AttitudeSource::Interpolated);
    }

    #[test]
    fn a_gap_wider_than_the_interpolation_limit_leaves_its_frames_without_attitude() {
        let mut stream = AttitudeStream::new(100_000);
        stream.push(&sample(0, -10.0, 50.0)).unwrap();
        stream
            .push(&sample(MAX_INTERPOLATION_GAP_US + 1, -10.0, 50.0))
            .unwrap();
        assert_eq!(stream.at(500_000).source, AttitudeSource::Stale);
    }

    #[test]
    fn slerp_takes_the_short_way_through_nadir_without_gimbal_lock() {
        // Straight down, heading north, then straight down, heading east: the optical
        // axis stays down all the way (Euler angles are undefined there).
        let down_north = euler_zyx(0.0, -FRAC_PI_2, 0.0);
        let down_east = euler_zyx(0.0, -FRAC_PI_2, FRAC_PI_2);
        let mut stream = AttitudeStream::new(0);
        stream
            .push(&sample_of(0, down_north, 30.0).unwrap())
            .unwrap();
        // The same rotation with the quaternion's sign flipped: the short way is kept.
        let flipped = UnitQuaternion::new_unchecked(-down_east.into_inner());
        stream
            .push(&sample_of(100, flipped, 30.0).unwrap())
            .unwrap();
        for t in [0, 25, 50, 75, 100] {
            let pose = stream.at(t).pose.unwrap();
            let forward = pose.camera_to_ned * Vector3::x();
            assert!((forward.z - 1.0).abs() < 1e-6, "t {t}: {forward:?}");
        }
        let halfway = stream.at(50).pose.unwrap();
        let right = halfway.camera_to_ned * Vector3::y();
        // Heading turned by 45 degrees, not 315.
        assert!(
            (right.y.atan2(right.x).to_degrees() - 135.0).abs() < 1e-4,
            "{right:?}"
        );
    }

    #[test]
    fn bad_samples_are_refused_and_leave_the_stream_as_it_was() {
        let mut stream = AttitudeStream::new(100_000);
        stream.push(&sample(1_000, -10.0, 50.0)).unwrap();
        stream.push(&sample(2_000, -12.0, 50.0)).unwrap();
        let before = stream.clone();
        let mut nan = sample(3_000, -10.0, 50.0);
        nan.orientation[2] = f32::NAN;
        let mut infinite_height = sample(3_000, -10.0, 50.0);
        infinite_height.height_m = f32::INFINITY;
        let mut not_unit = sample(3_000, -10.0, 50.0);
        not_unit.orientation = [0.9, 0.0, 0.0, 0.0];
        let cases = [
            ("duplicate", sample(2_000, -10.0, 50.0)),
            ("out of order", sample(1_500, -10.0, 50.0)),
            ("NaN", nan),
            ("infinite height", infinite_height),
            ("not unit", not_unit),
            (
                "far future",
                sample(2_000 + MAX_SAMPLE_LEAD_US + 1, -10.0, 50.0),
            ),
        ];
        for (name, bad) in cases {
            let err = stream.push(&bad).unwrap_err();
            assert_eq!(err.kind, ErrorKind::InvalidArgument, "{name}");
            assert_eq!(stream.samples, before.samples, "{name}");
            assert_eq!(
                (stream.first, stream.len),
                (before.first, before.len),
                "{name}"
            );
        }
        // A frame moves the far-future bound on.
        stream.note_frame(5_000_000);
        stream
            .push(&sample(5_000_000 + MAX_SAMPLE_LEAD_US, -10.0, 50.0))
            .unwrap();
    }

    #[test]
    fn the_ring_keeps_the_newest_samples() {
        let mut stream = AttitudeStream::new(0);
        for i in 0..(STREAM_CAPACITY as i64 + 10) {
            stream
                .push(&sample(i * 1_000, -(i as f64) * 0.1, 50.0))
                .unwrap();
        }
        assert_eq!(stream.len, STREAM_CAPACITY);
        assert_eq!(stream.get(0).pts_us, 10_000);
        let newest = STREAM_CAPACITY as i64 + 9;
        assert_eq!(stream.get(STREAM_CAPACITY - 1).pts_us, newest * 1_000);
        assert_eq!(stream.at(9_000).source, AttitudeSource::Stale);
        assert_eq!(
            stream.at(newest * 1_000 - 500).source,
            AttitudeSource::Interpolated
        );
    }

    #[test]
    fn a_gimbal_straight_down_looks_down_whatever_the_vehicle_does() {
        // MAVLink gimbal, earth frame: pitch -90 degrees.
        let down = euler_zyx(0.0, -FRAC_PI_2, 0.0).into_inner();
        let q = [down.w as f32, down.i as f32, down.j as f32, down.k as f32];
        let s = from_gimbal_device(0, q, GIMBAL_FLAG_YAW_IN_EARTH_FRAME, f32::NAN, 40.0).unwrap();
        assert!((axis(&s) - Vector3::z()).norm() < 1e-6);
        // Vehicle frame: the vehicle's yaw turns the image about the vertical, and
        // the optical axis stays down.
        let s = from_gimbal_device(0, q, GIMBAL_FLAG_YAW_IN_VEHICLE_FRAME, 1.0, 40.0).unwrap();
        assert!((axis(&s) - Vector3::z()).norm() < 1e-6);
        // DJI: x = pitch -90.
        let s = from_dji_gimbal(0, -90.0, 0.0, 37.0, 40.0).unwrap();
        assert!((axis(&s) - Vector3::z()).norm() < 1e-6);
    }

    #[test]
    fn yaw_in_the_vehicle_frame_adds_the_vehicles_heading_and_in_the_earth_frame_does_not() {
        // Gimbal: yaw 30 degrees, pitch -20.
        let g = euler_zyx(0.0, (-20f64).to_radians(), 30f64.to_radians()).into_inner();
        let q = [g.w as f32, g.i as f32, g.j as f32, g.k as f32];
        let vehicle_yaw = 45f32.to_radians();
        let heading = |s: &AttitudeSample| {
            let f = axis(s);
            f.y.atan2(f.x).to_degrees()
        };
        let earth = from_gimbal_device(0, q, GIMBAL_FLAG_YAW_IN_EARTH_FRAME, vehicle_yaw, 1.0);
        assert!((heading(&earth.unwrap()) - 30.0).abs() < 1e-4);
        let vehicle = from_gimbal_device(0, q, GIMBAL_FLAG_YAW_IN_VEHICLE_FRAME, vehicle_yaw, 1.0);
        assert!((heading(&vehicle.unwrap()) - 75.0).abs() < 1e-4);
        // The older flags: YAW_LOCK alone means the earth frame, no flag the vehicle's.
        let lock = from_gimbal_device(0, q, GIMBAL_FLAG_YAW_LOCK, vehicle_yaw, 1.0);
        assert!((heading(&lock.unwrap()) - 30.0).abs() < 1e-4);
        let none = from_gimbal_device(0, q, 0, vehicle_yaw, 1.0);
        assert!((heading(&none.unwrap()) - 75.0).abs() < 1e-4);
        // In the vehicle frame the vehicle's yaw is needed.
        let missing = from_gimbal_device(0, q, 0, f32::NAN, 1.0).unwrap_err();
        assert_eq!(missing.kind, ErrorKind::InvalidArgument);
    }

    #[test]
    fn a_rolled_vehicle_with_a_pitched_mount_is_composed_not_added() {
        // Vehicle rolled 30 degrees (right wing down), camera mounted looking straight
        // down: the belly, and the camera, point 30 degrees to the left of the vertical
        // (adding Euler angles would say "pitch -90, roll 30": straight down).
        let mount = euler_zyx(0.0, -FRAC_PI_2, 0.0).into_inner();
        let mount = [
            mount.w as f32,
            mount.i as f32,
            mount.j as f32,
            mount.k as f32,
        ];
        let s = from_vehicle_attitude(0, 30f32.to_radians(), 0.0, 0.0, Some(mount), 10.0).unwrap();
        let f = axis(&s);
        let expected = Vector3::new(0.0, -(30f64.to_radians().sin()), 30f64.to_radians().cos());
        assert!((f - expected).norm() < 1e-6, "{f:?}");
        // Without a mount the camera looks along the nose: pitch 10 degrees up.
        let s = from_vehicle_attitude(0, 0.0, 10f32.to_radians(), 0.0, None, 10.0).unwrap();
        assert!((axis(&s).z + 10f64.to_radians().sin()).abs() < 1e-6);
        // Bad input.
        assert!(from_vehicle_attitude(0, f32::NAN, 0.0, 0.0, None, 1.0).is_err());
        assert!(from_vehicle_attitude(0, 0.0, 0.0, 0.0, Some([2.0, 0.0, 0.0, 0.0]), 1.0).is_err());
        assert!(from_dji_gimbal(0, 0.0, 0.0, 0.0, f32::INFINITY).is_err());
    }
}
