//! The attitude entry points: the stream (`mroi_push_attitude`, `mroi_get_frame_info`)
//! and the adapters from what aircraft send, which are pure functions without a
//! context (their errors are read with `mroi_last_error(NULL)`, per thread).

use super::types::*;
use super::{guarded, set_create_error, with_context};
use crate::attitude::{self, klv, AttitudeSample, AttitudeSource};
use crate::error;
use crate::error::Error;

fn to_core(sample: &mroi_attitude_sample) -> AttitudeSample {
    AttitudeSample {
        pts_us: sample.pts_us,
        orientation: sample.orientation,
        height_m: sample.height_m,
    }
}

fn to_c(sample: &AttitudeSample) -> mroi_attitude_sample {
    mroi_attitude_sample {
        pts_us: sample.pts_us,
        orientation: sample.orientation,
        height_m: sample.height_m,
    }
}

/// Runs a context-free call: its error's message goes to `mroi_last_error(NULL)`.
fn context_free(body: impl FnOnce() -> Result<(), Error>) -> mroi_status {
    guarded(core::ptr::null(), || match body() {
        Ok(()) => MROI_OK,
        Err(err) => set_create_error(&err),
    })
}

/// Writes an adapter's sample to `out` (checked non-NULL first).
///
/// # Safety
/// `out` is NULL or writable.
unsafe fn adapter(
    name: &str,
    out: *mut mroi_attitude_sample,
    make: impl FnOnce() -> Result<AttitudeSample, Error>,
) -> mroi_status {
    context_free(|| {
        if out.is_null() {
            return Err(error!(NullPointer, "{name}: out is NULL"));
        }
        let sample = make()?;
        unsafe { out.write_unaligned(to_c(&sample)) };
        Ok(())
    })
}

/// Reads an optional `float[4]` quaternion.
///
/// # Safety
/// `q` is NULL or points to 4 readable floats.
unsafe fn quaternion(q: *const f32) -> Option<[f32; 4]> {
    (!q.is_null()).then(|| unsafe { core::ptr::read_unaligned(q.cast::<[f32; 4]>()) })
}

/// Adds one sample to the context's attitude stream. Samples come in time order
/// (`pts_us` strictly increasing); a duplicate or older time, NaN or infinity, a
/// quaternion whose norm is not within 0.001 of 1, or a time more than
/// `MROI_ATTITUDE_MAX_LEAD_US` ahead of the newest sample or frame is refused with
/// `MROI_ERROR_INVALID_ARGUMENT` and the stream stays as it was. A frame pushed with
/// a NULL attitude (or NaN in it) then takes the stream's attitude at its
/// `timestamp_us`: interpolated between the samples around it, extrapolated at most
/// `mroi_config.attitude_extrapolation_us` past them, otherwise none (see
/// `mroi_get_frame_info`). Never allocates.
///
/// # Safety
/// `ctx` comes from `mroi_create`; `sample` is NULL or readable.
#[no_mangle]
pub unsafe extern "C" fn mroi_push_attitude(
    ctx: *mut mroi_context,
    sample: *const mroi_attitude_sample,
) -> mroi_status {
    unsafe {
        with_context(ctx, |context| {
            let Some(sample) = sample.as_ref() else {
                return Err(error!(NullPointer, "mroi_push_attitude: sample is NULL"));
            };
            context.pipeline.push_attitude(&to_core(sample))
        })
    }
}

/// Describes the last frame `mroi_push_frame` took: its time, where its attitude came
/// from and how old it was, whether the horizon cutter ran, how many rectangles it
/// gave. Before the first frame: `MROI_ATTITUDE_NONE` and zeros. `info->struct_size`
/// must be at least `sizeof(mroi_frame_info)` (`MROI_ERROR_STRUCT_SIZE` otherwise); the
/// fields of this version are written, `struct_size` is kept.
///
/// # Safety
/// `ctx` comes from `mroi_create`; `info` is NULL or points to `info->struct_size`
/// writable bytes.
#[no_mangle]
pub unsafe extern "C" fn mroi_get_frame_info(
    ctx: *const mroi_context,
    info: *mut mroi_frame_info,
) -> mroi_status {
    unsafe {
        with_context(ctx.cast_mut(), |context| {
            if info.is_null() {
                return Err(error!(NullPointer, "mroi_get_frame_info: info is NULL"));
            }
            let size = core::ptr::read_unaligned(info.cast::<u32>());
            let ours = core::mem::size_of::<mroi_frame_info>() as u32;
            if size < ours {
                return Err(error!(
                    StructSize,
                    "mroi_frame_info.struct_size = {size} is smaller than this library's {ours}"
                ));
            }
            let pipeline = &context.pipeline;
            let (pts_us, attitude) = pipeline.last_frame();
            let source = match attitude.source {
                AttitudeSource::None => MROI_ATTITUDE_NONE,
                AttitudeSource::Frame => MROI_ATTITUDE_FRAME,
                AttitudeSource::Interpolated => MROI_ATTITUDE_INTERPOLATED,
                AttitudeSource::Extrapolated => MROI_ATTITUDE_EXTRAPOLATED,
                AttitudeSource::Stale => MROI_ATTITUDE_STALE,
            };
            info.write_unaligned(mroi_frame_info {
                struct_size: size,
                attitude_source: source,
                pts_us,
                attitude_age_us: attitude.age_us,
                horizon_known: pipeline.horizon_line().is_some() as u32,
                roi_count: pipeline.rois().len() as u32,
            });
            Ok(())
        })
    }
}

/// A sample from MAVLink `ATTITUDE` (#30: `roll`, `pitch`, `yaw` in radians, Z-Y-X
/// against north-east-down, pitch positive nose up, roll positive right wing down) for
/// a camera on a fixed mount: `mount` is the camera's orientation against the
/// vehicle's forward-right-down body axes as a unit quaternion `{w, x, y, z}` (NULL: the
/// camera looks along the nose, upright; a camera looking straight down is a pitch of
/// -90 degrees). The rotations are composed, not added, so a rolled vehicle tilts a
/// down-looking camera sideways. `height_m` as in `mroi_attitude_sample`. NaN,
/// infinity or a non-unit `mount`: `MROI_ERROR_INVALID_ARGUMENT`, `*out` untouched;
/// the message in `mroi_last_error(NULL)`.
///
/// # Safety
/// `mount` is NULL or points to 4 floats; `out` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mroi_attitude_from_mavlink(
    pts_us: i64,
    roll_rad: f32,
    pitch_rad: f32,
    yaw_rad: f32,
    mount: *const f32,
    height_m: f32,
    out: *mut mroi_attitude_sample,
) -> mroi_status {
    unsafe {
        adapter("mroi_attitude_from_mavlink", out, || {
            attitude::from_vehicle_attitude(
                pts_us,
                roll_rad,
                pitch_rad,
                yaw_rad,
                quaternion(mount),
                height_m,
            )
        })
    }
}

/// A sample from MAVLink `GIMBAL_DEVICE_ATTITUDE_STATUS` (#285): `q` its quaternion
/// `{w, x, y, z}` (the camera's forward-right-down axes, roll and pitch against the
/// horizon) and `flags` its `flags`. With `MROI_GIMBAL_YAW_IN_EARTH_FRAME`, or
/// `MROI_GIMBAL_YAW_LOCK` without `MROI_GIMBAL_YAW_IN_VEHICLE_FRAME`, its yaw is against
/// north; otherwise against the vehicle's heading, and `vehicle_yaw_rad` (the latest
/// `ATTITUDE.yaw`) is added (it must then be finite; the horizon does not depend on the
/// heading, so an old value does no harm to it). `height_m` as in
/// `mroi_attitude_sample`. Bad input: `MROI_ERROR_INVALID_ARGUMENT` (or
/// `MROI_ERROR_NULL_POINTER`), `*out` untouched.
///
/// # Safety
/// `q` is NULL or points to 4 floats; `out` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mroi_attitude_from_mavlink_gimbal(
    pts_us: i64,
    q: *const f32,
    flags: u32,
    vehicle_yaw_rad: f32,
    height_m: f32,
    out: *mut mroi_attitude_sample,
) -> mroi_status {
    unsafe {
        adapter("mroi_attitude_from_mavlink_gimbal", out, || {
            let q = quaternion(q).ok_or_else(|| {
                error!(NullPointer, "mroi_attitude_from_mavlink_gimbal: q is NULL")
            })?;
            attitude::from_gimbal_device(pts_us, q, flags, vehicle_yaw_rad, height_m)
        })
    }
}

/// A sample from DJI Payload SDK gimbal angles (`DJI_FC_SUBSCRIPTION_TOPIC_GIMBAL_ANGLES`,
/// a `T_DjiVector3f` in degrees against the ground frame: `x` = pitch, positive up, -90
/// = straight down; `y` = roll; `z` = yaw from north), applied yaw, then pitch, then
/// roll (Z-Y-X). `height_m` as in `mroi_attitude_sample` (not the SDK's altitude above
/// the take-off point when that was a deck). Bad input: `MROI_ERROR_INVALID_ARGUMENT`,
/// `*out` untouched.
///
/// # Safety
/// `out` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mroi_attitude_from_dji_gimbal(
    pts_us: i64,
    x_pitch_deg: f32,
    y_roll_deg: f32,
    z_yaw_deg: f32,
    height_m: f32,
    out: *mut mroi_attitude_sample,
) -> mroi_status {
    unsafe {
        adapter("mroi_attitude_from_dji_gimbal", out, || {
            attitude::from_dji_gimbal(pts_us, x_pitch_deg, y_roll_deg, z_yaw_deg, height_m)
        })
    }
}

/// Parses one MISB ST 0601 UAS Datalink Local Set packet (`packet[0..size]`: the 16-byte
/// key through the checksum, as FFmpeg's demuxer gives a KLV data stream's packet) and
/// makes the sample at `pts_us` (the packet's time in the frames' clock, from the
/// demuxer; the packet's own tag 2 time is in `values`). Reads tags 2, 5, 6, 7, 15, 18,
/// 19, 20, 90, 91 (90 and 91 where 6 and 7 hold their out-of-range value); skips unknown
/// tags; verifies the checksum (tag 1, last). The camera is the platform's rotation
/// (heading, pitch, roll) times the sensor's relative one (azimuth, elevation, roll);
/// its height is the sensor's true altitude (tag 15, above mean sea level). `values`
/// (may be NULL) receives every value read, also when no sample can be made. A
/// truncated or malformed packet, a wrong checksum, or one without platform pitch,
/// roll or sensor altitude: `MROI_ERROR_INVALID_ARGUMENT` with a message in
/// `mroi_last_error(NULL)`, `*out` untouched. Never allocates.
///
/// # Safety
/// `packet` points to `size` readable bytes; `out` is writable; `values` is NULL or
/// writable.
#[no_mangle]
pub unsafe extern "C" fn mroi_attitude_from_klv(
    packet: *const u8,
    size: usize,
    pts_us: i64,
    out: *mut mroi_attitude_sample,
    values: *mut mroi_klv_values,
) -> mroi_status {
    unsafe {
        adapter("mroi_attitude_from_klv", out, || {
            if packet.is_null() {
                return Err(error!(
                    NullPointer,
                    "mroi_attitude_from_klv: packet is NULL"
                ));
            }
            if size > isize::MAX as usize {
                return Err(error!(
                    InvalidArgument,
                    "mroi_attitude_from_klv: size {size} is too large"
                ));
            }
            let parsed = klv::parse(core::slice::from_raw_parts(packet, size))?;
            if !values.is_null() {
                values.write_unaligned(mroi_klv_values {
                    precision_time_us: parsed.precision_time_us.unwrap_or(0),
                    platform_heading_deg: parsed.platform_heading_deg,
                    platform_pitch_deg: parsed.platform_pitch_deg,
                    platform_roll_deg: parsed.platform_roll_deg,
                    sensor_true_altitude_m: parsed.sensor_true_altitude_m,
                    sensor_relative_azimuth_deg: parsed.sensor_relative_azimuth_deg,
                    sensor_relative_elevation_deg: parsed.sensor_relative_elevation_deg,
                    sensor_relative_roll_deg: parsed.sensor_relative_roll_deg,
                });
            }
            parsed.sample(pts_us)
        })
    }
}
