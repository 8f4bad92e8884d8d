//! Attitude CSV files: one line per frame, `altitude_m,pitch_rad,roll_rad,yaw_rad`
//! (SI units, the C API's convention); a header line is allowed; an empty field or
//! `nan` means unknown.

use maritime_roi::Attitude;
use std::fmt::Write as _;

/// The header line written by [`write`].
pub const HEADER: &str = "altitude_m,pitch_rad,roll_rad,yaw_rad";

fn field(text: Option<&str>, line: usize) -> Result<f32, String> {
    let text = text.unwrap_or("").trim();
    if text.is_empty() || text.eq_ignore_ascii_case("nan") {
        return Ok(f32::NAN);
    }
    text.parse::<f32>()
        .map_err(|_| format!("attitude line {line}: {text:?} is not a number"))
}

/// Parses the file's text into one attitude per frame.
pub fn parse(text: &str) -> Result<Vec<Attitude>, String> {
    let mut attitudes = Vec::new();
    for (index, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (index == 0 && line.starts_with(|c: char| c.is_ascii_alphabetic())) {
            continue;
        }
        let mut fields = line.split(',');
        let attitude = Attitude {
            altitude_m: field(fields.next(), index + 1)?,
            pitch_rad: field(fields.next(), index + 1)?,
            roll_rad: field(fields.next(), index + 1)?,
            yaw_rad: field(fields.next(), index + 1)?,
        };
        if fields.next().is_some() {
            return Err(format!("attitude line {}: more than 4 fields", index + 1));
        }
        attitudes.push(attitude);
    }
    Ok(attitudes)
}

/// Formats attitudes as the file's text.
pub fn write(attitudes: &[Attitude]) -> String {
    let mut text = String::from(HEADER);
    text.push('\n');
    for a in attitudes {
        let _ = writeln!(
            text,
            "{},{},{},{}",
            a.altitude_m, a.pitch_rad, a.roll_rad, a.yaw_rad
        );
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_reads_unknown_fields_as_nan() {
        let attitudes = [
            Attitude {
                altitude_m: 50.0,
                pitch_rad: -0.25,
                roll_rad: 0.01,
                yaw_rad: 1.5,
            },
            Attitude {
                altitude_m: 12.5,
                pitch_rad: -1.0,
                roll_rad: 0.0,
                yaw_rad: f32::NAN,
            },
        ];
        let parsed = parse(&write(&attitudes)).unwrap();
        assert_eq!(parsed[0], attitudes[0]);
        assert!(parsed[1].yaw_rad.is_nan());
        let parsed = parse("10,,nan\n").unwrap();
        assert_eq!(parsed[0].altitude_m, 10.0);
        assert!(
            parsed[0].pitch_rad.is_nan()
                && parsed[0].roll_rad.is_nan()
                && parsed[0].yaw_rad.is_nan()
        );
        assert!(parse("1,2,x,4\n").is_err());
        assert!(parse("1,2,3,4,5\n").is_err());
    }
}
