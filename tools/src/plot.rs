//! Pictures for people: the area-recall plot (SVG, one curve per detector, like the
//! paper's figure) and frames with the error heat map, the proposals and the boxes (PNG).

use crate::eval::{Picture, Report, SHARES};
use std::fmt::Write as _;
use std::path::Path;

const COLOURS: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b",
];

/// One curve of an area-recall plot: a name and its recall at each share of [`SHARES`].
pub struct Curve {
    /// The detector or method.
    pub name: String,
    /// Recall (0..1) at each share.
    pub recall: [f64; SHARES.len()],
    /// Its mean over 5% ... 95% (AR), for the legend.
    pub average_recall: f64,
}

/// The area-recall curves of an evaluation's detectors as an SVG document.
pub fn area_recall_svg(report: &Report, title: &str) -> String {
    let curves: Vec<Curve> = report
        .results
        .iter()
        .map(|result| Curve {
            name: result.detector.name().to_string(),
            recall: std::array::from_fn(|i| result.recall(i)),
            average_recall: result.average_recall(),
        })
        .collect();
    curves_svg(&curves, title)
}

/// Area-recall curves as an SVG document (one colour per curve, a legend with AR).
pub fn curves_svg(curves: &[Curve], title: &str) -> String {
    let (width, height) = (640.0, 440.0);
    let (left, right, top, bottom) = (60.0, 190.0, 40.0, 50.0);
    let plot_w = width - left - right;
    let plot_h = height - top - bottom;
    let x = |p: f64| left + p * plot_w;
    let y = |r: f64| top + (1.0 - r) * plot_h;
    let mut svg = String::new();
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(svg, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        svg,
        r#"<text x="{}" y="22" font-size="14" text-anchor="middle">{}</text>"#,
        left + plot_w / 2.0,
        escape(title)
    );
    for i in 0..=5 {
        let v = i as f64 / 5.0;
        let _ = writeln!(
            svg,
            r##"<line x1="{}" y1="{}" x2="{}" y2="{}" stroke="#ddd"/>"##,
            x(0.0),
            y(v),
            x(1.0),
            y(v)
        );
        let _ = writeln!(
            svg,
            r##"<line x1="{}" y1="{}" x2="{}" y2="{}" stroke="#ddd"/>"##,
            x(v),
            y(0.0),
            x(v),
            y(1.0)
        );
        let _ = writeln!(
            svg,
            r#"<text x="{}" y="{}" text-anchor="end">{:.0}%</text>"#,
            x(0.0) - 6.0,
            y(v) + 4.0,
            v * 100.0
        );
        let _ = writeln!(
            svg,
            r#"<text x="{}" y="{}" text-anchor="middle">{:.0}%</text>"#,
            x(v),
            y(0.0) + 18.0,
            v * 100.0
        );
    }
    let _ = writeln!(
        svg,
        r##"<rect x="{left}" y="{top}" width="{plot_w}" height="{plot_h}" fill="none" stroke="#444"/>"##
    );
    let _ = writeln!(
        svg,
        r#"<text x="{}" y="{}" text-anchor="middle">share of the frame transmitted (p)</text>"#,
        x(0.5),
        height - 10.0
    );
    let _ = writeln!(
        svg,
        r#"<text transform="translate(16 {}) rotate(-90)" text-anchor="middle">recall</text>"#,
        y(0.5)
    );
    for (index, curve) in curves.iter().enumerate() {
        let colour = COLOURS[index % COLOURS.len()];
        let points: Vec<String> = SHARES
            .iter()
            .zip(curve.recall)
            .map(|(&p, recall)| format!("{:.1},{:.1}", x(p as f64), y(recall)))
            .collect();
        let _ = writeln!(
            svg,
            r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="2"/>"#,
            points.join(" ")
        );
        for point in &points {
            let (px, py) = point.split_once(',').unwrap();
            let _ = writeln!(
                svg,
                r#"<circle cx="{px}" cy="{py}" r="3" fill="{colour}"/>"#
            );
        }
        let ly = top + 20.0 + 22.0 * index as f64;
        let lx = width - right + 16.0;
        let _ = writeln!(
            svg,
            r#"<line x1="{lx}" y1="{ly}" x2="{}" y2="{ly}" stroke="{colour}" stroke-width="3"/>"#,
            lx + 22.0
        );
        let _ = writeln!(
            svg,
            r#"<text x="{}" y="{}">{} (AR {:.1})</text>"#,
            lx + 28.0,
            ly + 4.0,
            escape(&curve.name),
            100.0 * curve.average_recall
        );
    }
    svg.push_str("</svg>\n");
    svg
}

/// `text` with `&`, `<`, `>` and `"` escaped, for SVG and HTML text and attributes.
pub fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Writes a picture as an RGB PNG at the analysis resolution: the luma in grey (black
/// without `show_frame`), the error as a red heat map (scaled to its 99.5th
/// percentile), proposals in green and ground-truth boxes in yellow (ignored areas in
/// blue).
pub fn write_picture(path: &Path, picture: &Picture, show_frame: bool) -> Result<(), String> {
    let (w, h) = picture.size;
    let mut sorted: Vec<f32> = picture.error.clone();
    sorted.sort_by(f32::total_cmp);
    let high = sorted[(sorted.len() * 995 / 1000).min(sorted.len() - 1)].max(1e-6);
    let mut rgb = vec![0u8; w * h * 3];
    for (i, px) in rgb.chunks_exact_mut(3).enumerate() {
        let grey = if show_frame {
            picture.luma[i] as f32 * 0.6
        } else {
            0.0
        };
        let heat = (picture.error[i] / high).min(1.0);
        px[0] = (grey + heat * (255.0 - grey)) as u8;
        px[1] = (grey * (1.0 - heat)) as u8;
        px[2] = (grey * (1.0 - heat)) as u8;
    }
    let d = picture.downscale as f64;
    let mut outline = |x: f64, y: f64, bw: f64, bh: f64, colour: [u8; 3]| {
        let (x0, y0) = ((x / d).max(0.0) as usize, (y / d).max(0.0) as usize);
        let x1 = (((x + bw) / d).ceil() as usize).clamp(1, w) - 1;
        let y1 = (((y + bh) / d).ceil() as usize).clamp(1, h) - 1;
        if x0 > x1 || y0 > y1 {
            return;
        }
        let mut set = |px: usize, py: usize| {
            rgb[(py * w + px) * 3..(py * w + px) * 3 + 3].copy_from_slice(&colour)
        };
        for px in x0..=x1 {
            set(px, y0);
            set(px, y1);
        }
        for py in y0..=y1 {
            set(x0, py);
            set(x1, py);
        }
    };
    for r in &picture.rects {
        outline(
            r.x as f64,
            r.y as f64,
            r.width as f64,
            r.height as f64,
            [0, 230, 0],
        );
    }
    for b in &picture.boxes {
        let colour = if b.category == crate::dataset::IGNORED {
            [60, 60, 255]
        } else {
            [255, 230, 0]
        };
        outline(b.x, b.y, b.w, b.h, colour);
    }
    let file = std::fs::File::create(path)
        .map_err(|e| format!("cannot create {}: {e}", path.display()))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder
        .write_header()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    writer
        .write_image_data(&rgb)
        .map_err(|e| format!("{}: {e}", path.display()))
}
