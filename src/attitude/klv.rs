//! MISB ST 0601 (UAS Datalink Local Set) KLV packets, as FFmpeg demuxes them from a
//! MPEG-TS data stream: one packet's attitude tags into a sample. Pure and
//! allocation-free; anything truncated or malformed is refused with a message.
//!
//! A packet is the 16-byte universal key of the local set, a BER length, and items of a
//! BER-OID tag, a BER length and a value; the last item is the checksum (tag 1), the
//! 16-bit sum of every byte before its value, even bytes high. Tags read here (others
//! are skipped): 2 precision time stamp (microseconds since 1970); 5 platform heading;
//! 6 / 7 platform pitch / roll, or 90 / 91 (their full-range forms) where 6 / 7 hold
//! the out-of-range value; 15 sensor true altitude; 18 / 19 / 20 sensor azimuth,
//! elevation and roll relative to the platform. The camera's rotation is the
//! platform's (heading, pitch, roll; Z-Y-X) times the sensor's relative one (azimuth,
//! elevation, roll; Z-Y-X); the sensor's true altitude (above mean sea level) is its
//! height above the sea.

use nalgebra::UnitQuaternion;

use super::{euler_zyx, sample_of, AttitudeSample};
use crate::error;
use crate::error::Result;

/// The universal key of the UAS Datalink Local Set.
pub const UAS_LOCAL_SET_KEY: [u8; 16] = [
    0x06, 0x0E, 0x2B, 0x34, 0x02, 0x0B, 0x01, 0x01, 0x0E, 0x01, 0x03, 0x01, 0x01, 0x00, 0x00, 0x00,
];

/// The values of one packet that make an attitude; NaN (or `None`) where absent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KlvValues {
    /// Tag 2, microseconds since 1970-01-01 UTC.
    pub precision_time_us: Option<u64>,
    /// Tag 5, degrees clockwise from north, 0..360.
    pub platform_heading_deg: f64,
    /// Tag 6 (or 90), degrees, positive nose up.
    pub platform_pitch_deg: f64,
    /// Tag 7 (or 91), degrees, positive right wing down.
    pub platform_roll_deg: f64,
    /// Tag 15, metres above mean sea level.
    pub sensor_true_altitude_m: f64,
    /// Tag 18, degrees, 0..360, clockwise from the platform's nose.
    pub sensor_relative_azimuth_deg: f64,
    /// Tag 19, degrees, -180..180, positive up.
    pub sensor_relative_elevation_deg: f64,
    /// Tag 20, degrees, 0..360.
    pub sensor_relative_roll_deg: f64,
}

impl KlvValues {
    const NONE: Self = Self {
        precision_time_us: None,
        platform_heading_deg: f64::NAN,
        platform_pitch_deg: f64::NAN,
        platform_roll_deg: f64::NAN,
        sensor_true_altitude_m: f64::NAN,
        sensor_relative_azimuth_deg: f64::NAN,
        sensor_relative_elevation_deg: f64::NAN,
        sensor_relative_roll_deg: f64::NAN,
    };

    /// The sample at `pts_us` (the packet's time in the frames' clock): needs the
    /// platform's pitch and roll and the sensor's altitude; a missing heading or sensor
    /// angle counts as 0 (the heading does not move the horizon; a sensor without
    /// relative angles looks along the nose).
    pub fn sample(&self, pts_us: i64) -> Result<AttitudeSample> {
        for (value, name) in [
            (self.platform_pitch_deg, "platform pitch (tag 6 or 90)"),
            (self.platform_roll_deg, "platform roll (tag 7 or 91)"),
            (self.sensor_true_altitude_m, "sensor true altitude (tag 15)"),
        ] {
            if value.is_nan() {
                return Err(error!(
                    InvalidArgument,
                    "KLV packet has no {name}: no attitude from it"
                ));
            }
        }
        let or_zero = |v: f64| if v.is_nan() { 0.0 } else { v.to_radians() };
        let platform = euler_zyx(
            self.platform_roll_deg.to_radians(),
            self.platform_pitch_deg.to_radians(),
            or_zero(self.platform_heading_deg),
        );
        let sensor: UnitQuaternion<f64> = euler_zyx(
            or_zero(self.sensor_relative_roll_deg),
            or_zero(self.sensor_relative_elevation_deg),
            or_zero(self.sensor_relative_azimuth_deg),
        );
        sample_of(
            pts_us,
            platform * sensor,
            self.sensor_true_altitude_m as f32,
        )
    }
}

/// Reads a BER length at `bytes[*at..]` (short form, or long form of 1-4 bytes).
fn ber_length(bytes: &[u8], at: &mut usize) -> Result<usize> {
    let first = *bytes
        .get(*at)
        .ok_or_else(|| error!(InvalidArgument, "KLV packet truncated in a length"))?;
    *at += 1;
    if first < 0x80 {
        return Ok(first as usize);
    }
    let count = (first & 0x7F) as usize;
    if count == 0 || count > 4 {
        return Err(error!(
            InvalidArgument,
            "KLV packet has a BER length of {count} bytes (1-4 accepted)"
        ));
    }
    let digits = bytes
        .get(*at..*at + count)
        .ok_or_else(|| error!(InvalidArgument, "KLV packet truncated in a length"))?;
    *at += count;
    Ok(digits.iter().fold(0usize, |n, &b| (n << 8) | b as usize))
}

/// Reads a BER-OID tag (7 bits per byte, high bit = more follow; at most 4 bytes).
fn ber_oid_tag(bytes: &[u8], at: &mut usize) -> Result<u32> {
    let mut tag = 0u32;
    for count in 0..4 {
        let byte = *bytes
            .get(*at)
            .ok_or_else(|| error!(InvalidArgument, "KLV packet truncated in a tag"))?;
        *at += 1;
        tag = (tag << 7) | (byte & 0x7F) as u32;
        if byte & 0x80 == 0 {
            if count > 0 && tag < 0x80 {
                return Err(error!(InvalidArgument, "KLV packet has a padded tag"));
            }
            return Ok(tag);
        }
    }
    Err(error!(
        InvalidArgument,
        "KLV packet has a tag longer than 4 bytes"
    ))
}

/// The 16-bit checksum of ST 0601 over `bytes` (even bytes high).
pub fn checksum(bytes: &[u8]) -> u16 {
    bytes.iter().enumerate().fold(0u16, |sum, (i, &b)| {
        sum.wrapping_add(if i % 2 == 0 {
            (b as u16) << 8
        } else {
            b as u16
        })
    })
}

/// A value of exactly `N` bytes, or an error naming the tag.
fn fixed<const N: usize>(tag: u32, value: &[u8]) -> Result<[u8; N]> {
    value.try_into().map_err(|_| {
        error!(
            InvalidArgument,
            "KLV tag {tag} is {} bytes long, not {N}",
            value.len()
        )
    })
}

/// `raw` of a signed integer mapped from `+-(2^(bits-1) - 1)` to `+-range`; NaN for
/// the out-of-range value `-2^(bits-1)`.
fn signed_angle(raw: i64, bits: u32, range: f64) -> f64 {
    let max = (1i64 << (bits - 1)) - 1;
    if raw == -max - 1 {
        f64::NAN
    } else {
        raw as f64 * range / max as f64
    }
}

/// `raw` of an unsigned integer of `bits` mapped from `0..2^bits - 1` to `low..high`.
fn unsigned_value(raw: u64, bits: u32, low: f64, high: f64) -> f64 {
    let max = ((1u128 << bits) - 1) as f64;
    low + raw as f64 * (high - low) / max
}

/// Parses one UAS Datalink Local Set packet (exactly `packet`, key to checksum).
pub fn parse(packet: &[u8]) -> Result<KlvValues> {
    if packet.len() < UAS_LOCAL_SET_KEY.len() || packet[..16] != UAS_LOCAL_SET_KEY {
        return Err(error!(
            InvalidArgument,
            "not a MISB ST 0601 packet: the first 16 bytes are not the UAS Datalink Local Set key"
        ));
    }
    let mut at = 16;
    let length = ber_length(packet, &mut at)?;
    if packet.len() - at != length {
        return Err(error!(
            InvalidArgument,
            "KLV packet's local set is {length} bytes, but {} follow its length",
            packet.len() - at
        ));
    }
    let mut values = KlvValues::NONE;
    let (mut pitch_out_of_range, mut roll_out_of_range) = (false, false);
    let (mut pitch_full, mut roll_full) = (f64::NAN, f64::NAN);
    let mut checked = false;
    while at < packet.len() {
        if checked {
            return Err(error!(
                InvalidArgument,
                "KLV packet has items after its checksum (tag 1 must come last)"
            ));
        }
        let tag_at = at;
        let tag = ber_oid_tag(packet, &mut at)?;
        let size = ber_length(packet, &mut at)?;
        let value = packet
            .get(at..at.saturating_add(size))
            .ok_or_else(|| error!(InvalidArgument, "KLV packet truncated in tag {tag}'s value"))?;
        match tag {
            1 => {
                let stored = u16::from_be_bytes(fixed::<2>(tag, value)?);
                let computed = checksum(&packet[..at]);
                if stored != computed {
                    return Err(error!(
                        InvalidArgument,
                        "KLV packet's checksum is {stored:#06x}, its bytes sum to {computed:#06x}"
                    ));
                }
                checked = true;
            }
            2 => values.precision_time_us = Some(u64::from_be_bytes(fixed::<8>(tag, value)?)),
            5 => {
                let raw = u16::from_be_bytes(fixed::<2>(tag, value)?);
                values.platform_heading_deg = unsigned_value(raw as u64, 16, 0.0, 360.0);
            }
            6 => {
                let raw = i16::from_be_bytes(fixed::<2>(tag, value)?);
                values.platform_pitch_deg = signed_angle(raw as i64, 16, 20.0);
                pitch_out_of_range = values.platform_pitch_deg.is_nan();
            }
            7 => {
                let raw = i16::from_be_bytes(fixed::<2>(tag, value)?);
                values.platform_roll_deg = signed_angle(raw as i64, 16, 50.0);
                roll_out_of_range = values.platform_roll_deg.is_nan();
            }
            15 => {
                let raw = u16::from_be_bytes(fixed::<2>(tag, value)?);
                values.sensor_true_altitude_m = unsigned_value(raw as u64, 16, -900.0, 19_000.0);
            }
            18 => {
                let raw = u32::from_be_bytes(fixed::<4>(tag, value)?);
                values.sensor_relative_azimuth_deg = unsigned_value(raw as u64, 32, 0.0, 360.0);
            }
            19 => {
                let raw = i32::from_be_bytes(fixed::<4>(tag, value)?);
                values.sensor_relative_elevation_deg = signed_angle(raw as i64, 32, 180.0);
            }
            20 => {
                let raw = u32::from_be_bytes(fixed::<4>(tag, value)?);
                values.sensor_relative_roll_deg = unsigned_value(raw as u64, 32, 0.0, 360.0);
            }
            90 => {
                pitch_full =
                    signed_angle(i32::from_be_bytes(fixed::<4>(tag, value)?) as i64, 32, 90.0)
            }
            91 => {
                roll_full =
                    signed_angle(i32::from_be_bytes(fixed::<4>(tag, value)?) as i64, 32, 90.0)
            }
            _ => {}
        }
        debug_assert!(at > tag_at);
        at += size;
    }
    if !checked {
        return Err(error!(
            InvalidArgument,
            "KLV packet has no checksum (tag 1)"
        ));
    }
    // The full-range forms stand in where the short ones are absent or out of range.
    if values.platform_pitch_deg.is_nan() || pitch_out_of_range {
        values.platform_pitch_deg = pitch_full;
    }
    if values.platform_roll_deg.is_nan() || roll_out_of_range {
        values.platform_roll_deg = roll_full;
    }
    Ok(values)
}

/// Test and tool support: a packet of `items` (tag, value) with the key, the length
/// and a correct checksum (short-form tags and lengths, values under 128 bytes).
pub fn build_packet(items: &[(u8, &[u8])], out: &mut [u8]) -> Option<usize> {
    let body: usize = items.iter().map(|(_, v)| 2 + v.len()).sum::<usize>() + 4;
    if body >= 128
        || out.len() < 17 + body
        || items.iter().any(|(t, v)| *t >= 128 || v.len() >= 128)
    {
        return None;
    }
    out[..16].copy_from_slice(&UAS_LOCAL_SET_KEY);
    out[16] = body as u8;
    let mut at = 17;
    for (tag, value) in items {
        out[at] = *tag;
        out[at + 1] = value.len() as u8;
        out[at + 2..at + 2 + value.len()].copy_from_slice(value);
        at += 2 + value.len();
    }
    out[at] = 1;
    out[at + 1] = 2;
    let sum = checksum(&out[..at + 2]);
    out[at + 2..at + 4].copy_from_slice(&sum.to_be_bytes());
    Some(at + 4)
}

/// Test and tool support: the packet of a known attitude (tags 2, 5, 6, 7, 15, 19;
/// platform pitch / roll in tags 6 / 7 when within their range, else the out-of-range
/// value there and tags 90 / 91); its length in `out`, `None` if `out` is too small.
pub fn encode_attitude(
    precision_time_us: u64,
    heading_deg: f64,
    pitch_deg: f64,
    roll_deg: f64,
    sensor_elevation_deg: f64,
    altitude_m: f64,
    out: &mut [u8],
) -> Option<usize> {
    let signed = |v: f64, range: f64, bits: u32| {
        let max = ((1i64 << (bits - 1)) - 1) as f64;
        (v / range * max).round() as i64
    };
    let unsigned = |v: f64, low: f64, high: f64, bits: u32| {
        let max = ((1u128 << bits) - 1) as f64;
        ((v - low) / (high - low) * max).round() as u64
    };
    let time = precision_time_us.to_be_bytes();
    let heading = (unsigned(heading_deg.rem_euclid(360.0), 0.0, 360.0, 16) as u16).to_be_bytes();
    let short_pitch = pitch_deg.abs() <= 20.0;
    let short_roll = roll_deg.abs() <= 50.0;
    let pitch = if short_pitch {
        (signed(pitch_deg, 20.0, 16) as i16).to_be_bytes()
    } else {
        i16::MIN.to_be_bytes()
    };
    let roll = if short_roll {
        (signed(roll_deg, 50.0, 16) as i16).to_be_bytes()
    } else {
        i16::MIN.to_be_bytes()
    };
    let pitch_full = (signed(pitch_deg, 90.0, 32) as i32).to_be_bytes();
    let roll_full = (signed(roll_deg, 90.0, 32) as i32).to_be_bytes();
    let altitude = (unsigned(altitude_m, -900.0, 19_000.0, 16) as u16).to_be_bytes();
    let elevation = (signed(sensor_elevation_deg, 180.0, 32) as i32).to_be_bytes();
    let mut items: [(u8, &[u8]); 8] = [(0, &[]); 8];
    let mut count = 0;
    for (tag, value) in [
        (2u8, &time[..]),
        (5, &heading[..]),
        (6, &pitch[..]),
        (7, &roll[..]),
        (15, &altitude[..]),
        (19, &elevation[..]),
    ] {
        items[count] = (tag, value);
        count += 1;
    }
    if !short_pitch {
        items[count] = (90, &pitch_full[..]);
        count += 1;
    }
    if !short_roll {
        items[count] = (91, &roll_full[..]);
        count += 1;
    }
    build_packet(&items[..count], out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::ErrorKind;
    use nalgebra::Vector3;

    fn packet(pitch: f64, roll: f64, elevation: f64) -> ([u8; 128], usize) {
        let mut out = [0u8; 128];
        let n = encode_attitude(
            1_700_000_000_000_000,
            90.0,
            pitch,
            roll,
            elevation,
            120.0,
            &mut out,
        )
        .unwrap();
        (out, n)
    }

    #[test]
    fn a_packet_gives_its_values_and_a_sample() {
        let (bytes, n) = packet(5.0, -30.0, -60.0);
        let values = parse(&bytes[..n]).unwrap();
        assert_eq!(values.precision_time_us, Some(1_700_000_000_000_000));
        assert!((values.platform_heading_deg - 90.0).abs() < 0.01);
        assert!((values.platform_pitch_deg - 5.0).abs() < 0.001);
        assert!((values.platform_roll_deg + 30.0).abs() < 0.002);
        assert!((values.sensor_relative_elevation_deg + 60.0).abs() < 1e-6);
        assert!((values.sensor_true_altitude_m - 120.0).abs() < 0.2);
        assert!(values.sensor_relative_azimuth_deg.is_nan());
        let sample = values.sample(42).unwrap();
        assert_eq!(sample.pts_us, 42);
        // Platform level but for the roll; sensor 60 degrees down: the optical axis
        // points 60 degrees down from a nose 5 degrees up, rolled 30 degrees left.
        let pose = super::super::CameraPose::of(&sample);
        let expected = euler_zyx((-30f64).to_radians(), 5f64.to_radians(), 90f64.to_radians())
            * euler_zyx(0.0, (-60f64).to_radians(), 0.0);
        let (f, e) = (pose.camera_to_ned * Vector3::x(), expected * Vector3::x());
        assert!((f - e).norm() < 1e-4, "{f:?} vs {e:?}");
    }

    #[test]
    fn out_of_range_short_angles_fall_back_to_the_full_range_tags() {
        let (bytes, n) = packet(-35.0, 70.0, 0.0);
        let values = parse(&bytes[..n]).unwrap();
        assert!((values.platform_pitch_deg + 35.0).abs() < 1e-6);
        assert!((values.platform_roll_deg - 70.0).abs() < 1e-6);
        // Without the full-range tags the angle is unknown, and so is the sample.
        let short = [
            (6u8, &i16::MIN.to_be_bytes()[..]),
            (7, &[0u8, 0][..]),
            (15, &[0x10u8, 0][..]),
        ];
        let mut out = [0u8; 64];
        let n = build_packet(&short, &mut out).unwrap();
        let values = parse(&out[..n]).unwrap();
        assert!(values.platform_pitch_deg.is_nan());
        assert_eq!(
            values.sample(0).unwrap_err().kind,
            ErrorKind::InvalidArgument
        );
    }

    #[test]
    fn unknown_tags_and_long_forms_are_read_past() {
        // Tag 65 (version) and a two-byte BER-OID tag (200) with a long-form length.
        let (bytes, n) = packet(1.0, 2.0, -45.0);
        let mut longer = Vec::from(&bytes[..17]);
        longer.extend_from_slice(&[65, 1, 17]);
        longer.extend_from_slice(&[0x81, 0x48, 0x81, 3, 9, 9, 9]);
        longer.extend_from_slice(&bytes[17..n - 4]);
        longer[16] = (longer.len() - 17 + 4) as u8;
        longer.extend_from_slice(&[1, 2]);
        let sum = checksum(&longer);
        longer.extend_from_slice(&sum.to_be_bytes());
        let values = parse(&longer).unwrap();
        assert!((values.platform_roll_deg - 2.0).abs() < 0.002);
    }

    #[test]
    fn every_malformed_packet_is_refused_with_a_message() {
        let (good, n) = packet(3.0, 4.0, -30.0);
        let good = &good[..n];
        assert!(parse(good).is_ok());
        let mut cases: Vec<(&str, Vec<u8>)> = Vec::new();
        cases.push(("empty", Vec::new()));
        cases.push(("key only", good[..16].to_vec()));
        let mut wrong_key = good.to_vec();
        wrong_key[3] ^= 1;
        cases.push(("wrong key", wrong_key));
        for cut in [17, 20, n - 3, n - 1] {
            cases.push(("truncated", good[..cut].to_vec()));
        }
        let mut extra = good.to_vec();
        extra.push(0);
        cases.push(("trailing byte", extra));
        let mut flipped = good.to_vec();
        flipped[20] ^= 0x40;
        cases.push(("bad checksum", flipped));
        let mut long_length = good.to_vec();
        long_length[16] = 0x85;
        cases.push(("BER length of 5 bytes", long_length));
        let mut zero_length_form = good.to_vec();
        zero_length_form[16] = 0x80;
        cases.push(("BER length of 0 bytes", zero_length_form));
        // An item whose length runs past the end.
        let mut overrun = good.to_vec();
        overrun[18] = 100;
        cases.push(("value past the end", overrun));
        // A tag of the wrong size (tag 5 with 3 bytes), checksum fixed up.
        let mut out = [0u8; 64];
        let k = build_packet(&[(5, &[1, 2, 3])], &mut out).unwrap();
        cases.push(("wrong value size", out[..k].to_vec()));
        // No checksum.
        let mut no_sum = good[..n - 4].to_vec();
        no_sum[16] -= 4;
        cases.push(("no checksum", no_sum));
        // Items after the checksum.
        let mut after = good.to_vec();
        after.extend_from_slice(&[65, 1, 17]);
        after[16] += 3;
        cases.push(("item after the checksum", after));
        // A tag of five BER-OID bytes.
        let mut long_tag = good[..17].to_vec();
        long_tag.extend_from_slice(&[0x81, 0x81, 0x81, 0x81, 0x01, 0]);
        long_tag[16] = 6;
        cases.push(("tag of 5 bytes", long_tag));
        for (name, bytes) in &cases {
            let err = parse(bytes).unwrap_err();
            assert_eq!(err.kind, ErrorKind::InvalidArgument, "{name}");
            assert!(!err.message.as_str().is_empty(), "{name}");
        }
    }
}
