//! `mroi composite`: a labelled sequence built from real pixels, for validating on
//! footage no model was trained on. The background is an object-free window of a real
//! frame (for example one of the Lake Constance 4K frames, which carry no labels); the
//! objects are the labelled boxes of a SeaDronesSee dataset, cut out along their boxes
//! with a soft edge a few pixels wide, their colours shifted from their own water's to
//! the background's. Between frames the camera pans over the background, the water
//! moves (a smooth displacement field, larger near the camera, i.e. towards the
//! bottom), and every object drifts on the water and bobs (size and brightness). Same
//! arguments, same pixels.

use crate::dataset::{Dataset, IGNORED};
use crate::synth::Truth;

/// What to build.
#[derive(Clone, Debug)]
pub struct Params {
    /// Frames to render.
    pub frames: u32,
    /// Objects pasted into the scene.
    pub objects: u32,
    /// Seed of every random choice.
    pub seed: u32,
    /// Output pixels per background pixel (0.5 turns a 4K window into half size).
    pub scale: f32,
    /// Camera pan over the background, output pixels per frame (x, y).
    pub pan_px: (f32, f32),
    /// Amplitude of the water's displacement at the bottom row, output pixels (a third
    /// of it at the top row).
    pub wave_px: f32,
    /// Object size multiplier at the top and at the bottom of the frame (perspective).
    pub object_scale: (f32, f32),
    /// The background's own objects, boxes in the window's pixels: their pixels move
    /// with the water and the camera, their boxes with the camera (the water's
    /// displacement, at most `wave_px`, is left out), labelled in every frame as the
    /// pasted ones are.
    pub background_objects: Vec<Truth>,
    /// How much of each pasted object's colour is kept: 1 as cut out; 0 its brightness
    /// only, on the water's own colour (an object that stands out from the water in
    /// luma and not in chroma: a white or grey hull, wreckage, a dark wetsuit).
    pub saturation: f32,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            frames: 24,
            objects: 14,
            seed: 1,
            scale: 0.5,
            pan_px: (3.0, 1.5),
            wave_px: 1.5,
            object_scale: (0.6, 1.2),
            background_objects: Vec::new(),
            saturation: 1.0,
        }
    }
}

/// An RGB image, 8 bits per channel, packed.
#[derive(Clone, Debug)]
pub struct Rgb {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height * 3` bytes.
    pub pixels: Vec<u8>,
}

impl Rgb {
    /// Bilinear sample of channel `c` at (`x`, `y`), clamped to the image.
    fn sample(&self, x: f32, y: f32, c: usize) -> f32 {
        let x = x.clamp(0.0, (self.width - 1) as f32);
        let y = y.clamp(0.0, (self.height - 1) as f32);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let at = |x: usize, y: usize| self.pixels[(y * self.width + x) * 3 + c] as f32;
        let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
        let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
        top * (1.0 - fy) + bottom * fy
    }

    /// The window (`x`, `y`, `w`, `h`) as a new image.
    pub fn crop(&self, (x, y, w, h): (usize, usize, usize, usize)) -> Result<Rgb, String> {
        if w == 0 || h == 0 || x + w > self.width || y + h > self.height {
            return Err(format!(
                "window {x},{y},{w},{h} is outside the {}x{} image",
                self.width, self.height
            ));
        }
        let mut pixels = Vec::with_capacity(w * h * 3);
        for row in y..y + h {
            let start = (row * self.width + x) * 3;
            pixels.extend_from_slice(&self.pixels[start..start + w * 3]);
        }
        Ok(Rgb {
            width: w,
            height: h,
            pixels,
        })
    }
}

/// A labelled object cut out of a frame: its pixels with a margin, and where its box
/// lies in them.
#[derive(Clone, Debug)]
pub struct Patch {
    /// The pixels, box plus margin.
    pub image: Rgb,
    /// The box inside `image`: left, top, width, height.
    pub object: (f32, f32, f32, f32),
    /// Mean colour of the patch's border (the water around the object).
    pub water: [f32; 3],
    /// Category id.
    pub category: u32,
}

/// Every labelled, non-ignored box of the dataset's images that lies at least its
/// margin inside its frame, cut out with a margin of half its size (at least 6 pixels);
/// the last `holdout_last` frames of the longest sequence are left out (the frames a
/// trainer holds out for validation).
pub fn patches(dataset: &Dataset, holdout_last: usize) -> Result<Vec<Patch>, String> {
    let mut out = Vec::new();
    let longest = dataset
        .sequences
        .iter()
        .map(|s| s.samples.len())
        .max()
        .unwrap_or(0);
    let mut held_out = false;
    for sequence in &dataset.sequences {
        let mut count = sequence.samples.len();
        if count == longest && !held_out {
            held_out = true;
            count = count.saturating_sub(holdout_last);
        }
        for sample in &sequence.samples[..count] {
            let (_, rgb) = dataset.pixels(sample)?;
            let frame = Rgb {
                width: sample.width as usize,
                height: sample.height as usize,
                pixels: rgb,
            };
            for b in sample.boxes.iter().filter(|b| b.category != IGNORED) {
                let margin = (0.5 * b.w.max(b.h)).max(6.0);
                let x0 = (b.x - margin).floor();
                let y0 = (b.y - margin).floor();
                let x1 = (b.x + b.w + margin).ceil();
                let y1 = (b.y + b.h + margin).ceil();
                if x0 < 0.0 || y0 < 0.0 || x1 > frame.width as f64 || y1 > frame.height as f64 {
                    continue;
                }
                let window = (
                    x0 as usize,
                    y0 as usize,
                    (x1 - x0) as usize,
                    (y1 - y0) as usize,
                );
                let image = frame.crop(window)?;
                let water = border_mean(&image);
                out.push(Patch {
                    image,
                    object: ((b.x - x0) as f32, (b.y - y0) as f32, b.w as f32, b.h as f32),
                    water,
                    category: b.category,
                });
            }
        }
    }
    Ok(out)
}

/// Mean colour of the outermost two pixels of an image.
fn border_mean(image: &Rgb) -> [f32; 3] {
    let mut sum = [0.0f64; 3];
    let mut count = 0.0f64;
    for y in 0..image.height {
        for x in 0..image.width {
            let border = x < 2 || y < 2 || x + 2 >= image.width || y + 2 >= image.height;
            if border {
                for (c, s) in sum.iter_mut().enumerate() {
                    *s += image.pixels[(y * image.width + x) * 3 + c] as f64;
                }
                count += 1.0;
            }
        }
    }
    sum.map(|s| (s / count.max(1.0)) as f32)
}

/// Deterministic uniform values in [0, 1).
struct Random(u64);

impl Random {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }

    fn range(&mut self, low: f32, high: f32) -> f32 {
        low + (high - low) * self.next()
    }
}

/// One object in the scene, in background (scene) output pixels.
struct Placed {
    patch: usize,
    centre: (f32, f32),
    drift: (f32, f32),
    size: f32,
    bob_phase: f32,
}

/// The sequence: background, objects and motion.
pub struct Composite {
    params: Params,
    /// The background windows: frame `t` shows the `t`-th (modulo their count).
    backgrounds: Vec<Rgb>,
    patches: Vec<Patch>,
    placed: Vec<Placed>,
    /// Output frame size.
    pub size: (usize, usize),
    waves: [(f32, f32, f32, f32); 3],
}

impl Composite {
    /// Places `params.objects` objects (chosen from `patches`) over the background
    /// windows (one still, or a real video's frames, all of one size); the output frame
    /// is the window at `params.scale` less the pan's travel.
    pub fn new(params: Params, backgrounds: Vec<Rgb>, patches: Vec<Patch>) -> Result<Self, String> {
        if patches.is_empty() {
            return Err("no labelled object to paste".into());
        }
        let Some(background) = backgrounds.first() else {
            return Err("no background".into());
        };
        if backgrounds
            .iter()
            .any(|b| (b.width, b.height) != (background.width, background.height))
        {
            return Err("the background frames differ in size".into());
        }
        let travel = (
            params.pan_px.0.abs() * params.frames as f32,
            params.pan_px.1.abs() * params.frames as f32,
        );
        let scene = (
            background.width as f32 * params.scale,
            background.height as f32 * params.scale,
        );
        let size = (
            ((scene.0 - travel.0 - 4.0) as usize) & !1,
            ((scene.1 - travel.1 - 4.0) as usize) & !1,
        );
        if size.0 < 64 || size.1 < 64 {
            return Err(format!(
                "the window at scale {} leaves a {}x{} frame after the pan",
                params.scale, size.0, size.1
            ));
        }
        let mut random = Random(params.seed as u64 ^ 0x5eed_c0de_1234_5678);
        let mut placed = Vec::new();
        for _ in 0..params.objects {
            placed.push(Placed {
                patch: (random.next() * patches.len() as f32) as usize % patches.len(),
                centre: (
                    random.range(0.05, 0.95) * scene.0,
                    random.range(0.05, 0.95) * scene.1,
                ),
                drift: (random.range(-0.4, 0.4), random.range(-0.4, 0.4)),
                size: random.range(0.85, 1.15),
                bob_phase: random.range(0.0, std::f32::consts::TAU),
            });
        }
        let mut wave = || {
            (
                random.range(0.004, 0.02),
                random.range(0.004, 0.02),
                random.range(0.3, 0.9),
                random.range(0.0, std::f32::consts::TAU),
            )
        };
        let waves = [wave(), wave(), wave()];
        Ok(Self {
            params,
            backgrounds,
            patches,
            placed,
            size,
            waves,
        })
    }

    /// The camera's offset over the scene at frame `t`, output pixels.
    fn offset(&self, t: u32) -> (f32, f32) {
        let (px, py) = self.params.pan_px;
        let start = |p: f32| {
            if p < 0.0 {
                -p * self.params.frames as f32
            } else {
                0.0
            }
        };
        (
            start(px) + px * t as f32 + 2.0,
            start(py) + py * t as f32 + 2.0,
        )
    }

    /// Object size multiplier at output row `y` (perspective: smaller far away).
    fn perspective(&self, y: f32) -> f32 {
        let (top, bottom) = self.params.object_scale;
        top + (bottom - top) * (y / self.size.1 as f32).clamp(0.0, 1.0)
    }

    /// Frame `t` as packed RGB, and its boxes.
    pub fn frame(&self, t: u32) -> (Rgb, Vec<Truth>) {
        let (width, height) = self.size;
        let (ox, oy) = self.offset(t);
        let inv = 1.0 / self.params.scale;
        let mut pixels = vec![0u8; width * height * 3];
        let time = t as f32;
        let background = &self.backgrounds[t as usize % self.backgrounds.len()];
        for y in 0..height {
            let amplitude = self.params.wave_px * (0.33 + 0.67 * y as f32 / height as f32);
            for x in 0..width {
                let (sx, sy) = (x as f32 + ox, y as f32 + oy);
                let (mut dx, mut dy) = (0.0, 0.0);
                for &(kx, ky, speed, phase) in &self.waves {
                    let angle = kx * sx + ky * sy + speed * time + phase;
                    dx += angle.sin();
                    dy += angle.cos();
                }
                let (bx, by) = (
                    (sx + amplitude * dx / 3.0) * inv,
                    (sy + amplitude * dy / 3.0) * inv,
                );
                for c in 0..3 {
                    pixels[(y * width + x) * 3 + c] =
                        background.sample(bx, by, c).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        let mut frame = Rgb {
            width,
            height,
            pixels,
        };
        let scale = self.params.scale;
        let mut truth: Vec<Truth> = (self.params.background_objects)
            .iter()
            .filter_map(|b| {
                let moved = Truth {
                    x: b.x * scale - ox,
                    y: b.y * scale - oy,
                    w: b.w * scale,
                    h: b.h * scale,
                    category: b.category,
                };
                visible_part(moved, width, height)
            })
            .collect();
        for object in &self.placed {
            let centre = (
                object.centre.0 + object.drift.0 * time - ox,
                object.centre.1 + object.drift.1 * time - oy,
            );
            let bob = (0.9 * time + object.bob_phase).sin();
            let zoom = object.size * self.perspective(centre.1) * (1.0 + 0.05 * bob);
            if let Some(b) = self.paste(&mut frame, object.patch, centre, zoom, 1.0 + 0.04 * bob) {
                truth.push(b);
            }
        }
        (frame, truth)
    }

    /// Pastes patch `index` centred at `centre` (output pixels) scaled by `zoom`, its
    /// brightness times `gain`, with a soft edge just outside its box; returns the
    /// object's box when at least half of it lies inside the frame.
    fn paste(
        &self,
        frame: &mut Rgb,
        index: usize,
        centre: (f32, f32),
        zoom: f32,
        gain: f32,
    ) -> Option<Truth> {
        let patch = &self.patches[index];
        let (ow, oh) = (
            patch.image.width as f32 * zoom,
            patch.image.height as f32 * zoom,
        );
        let (left, top) = (centre.0 - ow / 2.0, centre.1 - oh / 2.0);
        // The water under the patch, to shift its colours onto.
        let (cx, cy) = (
            (centre.0.round() as isize).clamp(0, frame.width as isize - 1) as usize,
            (centre.1.round() as isize).clamp(0, frame.height as isize - 1) as usize,
        );
        let local = local_mean(frame, cx, cy, (ow.max(oh) / 2.0) as usize + 2);
        let (bx, by, bw, bh) = patch.object;
        // The soft edge: 1 inside the object's box, falling to 0 over `FEATHER` of the
        // box's shorter side (1.5 to 4 patch pixels) outside it, so that nearly none
        // of the water around the object comes with it (a wider matte carried a halo
        // of the source video's water, calmer than the background's, around every
        // object).
        let feather = (FEATHER * bw.min(bh)).clamp(1.5, 4.0);
        let x_range =
            (left.floor().max(0.0) as usize)..((left + ow).ceil().min(frame.width as f32) as usize);
        let y_range =
            (top.floor().max(0.0) as usize)..((top + oh).ceil().min(frame.height as f32) as usize);
        let saturation = self.params.saturation;
        for y in y_range {
            for x in x_range.clone() {
                let (px, py) = ((x as f32 - left) / zoom, (y as f32 - top) / zoom);
                let outside_x = (bx - px).max(px - (bx + bw)).max(0.0);
                let outside_y = (by - py).max(py - (by + bh)).max(0.0);
                let distance = (outside_x * outside_x + outside_y * outside_y).sqrt();
                let s = (1.0 - distance / feather).clamp(0.0, 1.0);
                let alpha = s * s * (3.0 - 2.0 * s);
                if alpha <= 0.0 {
                    continue;
                }
                let pixel = (y * frame.width + x) * 3;
                // The object's difference from its own water, its colour kept by
                // `saturation` and the rest of it as the same brightness in every channel.
                let difference: [f32; 3] =
                    core::array::from_fn(|c| patch.image.sample(px, py, c) - patch.water[c]);
                let [r, g, b] = difference;
                let luma = bt601_luma(r, g, b);
                for (c, &local) in local.iter().enumerate() {
                    let kept = saturation * difference[c] + (1.0 - saturation) * luma;
                    let value = kept * gain + local;
                    let slot = &mut frame.pixels[pixel + c];
                    *slot = (*slot as f32 * (1.0 - alpha) + value * alpha)
                        .round()
                        .clamp(0.0, 255.0) as u8;
                }
            }
        }
        let b = Truth {
            x: left + bx * zoom,
            y: top + by * zoom,
            w: bw * zoom,
            h: bh * zoom,
            category: patch.category,
        };
        visible_part(b, frame.width, frame.height)
    }
}

/// The part of box `b` inside a `width x height` frame, when at least half of it is.
fn visible_part(b: Truth, width: usize, height: usize) -> Option<Truth> {
    let visible_w = (b.x + b.w).min(width as f32) - b.x.max(0.0);
    let visible_h = (b.y + b.h).min(height as f32) - b.y.max(0.0);
    if visible_w <= 0.0 || visible_h <= 0.0 || visible_w * visible_h < 0.5 * b.w * b.h {
        return None;
    }
    Some(Truth {
        x: b.x.max(0.0),
        y: b.y.max(0.0),
        w: visible_w,
        h: visible_h,
        ..b
    })
}

/// The width of a pasted object's soft edge outside its box, as a share of the box's
/// shorter side.
const FEATHER: f32 = 0.1;

/// Mean colour of the square of half-size `radius` around (`cx`, `cy`), clipped to the frame.
fn local_mean(frame: &Rgb, cx: usize, cy: usize, radius: usize) -> [f32; 3] {
    let mut sum = [0.0f64; 3];
    let mut count = 0.0f64;
    let step = (radius / 8).max(1);
    for y in (cy.saturating_sub(radius)..(cy + radius + 1).min(frame.height)).step_by(step) {
        for x in (cx.saturating_sub(radius)..(cx + radius + 1).min(frame.width)).step_by(step) {
            for (c, s) in sum.iter_mut().enumerate() {
                *s += frame.pixels[(y * frame.width + x) * 3 + c] as f64;
            }
            count += 1.0;
        }
    }
    sum.map(|s| (s / count.max(1.0)) as f32)
}

/// The BT.601 luma of a colour (or of a difference of colours).
fn bt601_luma(r: f32, g: f32, b: f32) -> f32 {
    0.299 * r + 0.587 * g + 0.114 * b
}

/// Packed RGB to I420 with the BT.601 full-range (JFIF) transform, chroma averaged
/// over 2x2 pixels (width and height even).
pub fn rgb_to_i420(image: &Rgb) -> Vec<u8> {
    let (w, h) = (image.width, image.height);
    let mut out = vec![0u8; w * h + 2 * (w / 2) * (h / 2)];
    let (luma, chroma) = out.split_at_mut(w * h);
    let (u_plane, v_plane) = chroma.split_at_mut((w / 2) * (h / 2));
    let rgb = |x: usize, y: usize| {
        let i = (y * w + x) * 3;
        (
            image.pixels[i] as f32,
            image.pixels[i + 1] as f32,
            image.pixels[i + 2] as f32,
        )
    };
    for y in 0..h {
        for x in 0..w {
            let (r, g, b) = rgb(x, y);
            luma[y * w + x] = bt601_luma(r, g, b).round().clamp(0.0, 255.0) as u8;
        }
    }
    for y in 0..h / 2 {
        for x in 0..w / 2 {
            let (mut u, mut v) = (0.0, 0.0);
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (r, g, b) = rgb(2 * x + dx, 2 * y + dy);
                u += 128.0 - 0.168736 * r - 0.331264 * g + 0.5 * b;
                v += 128.0 + 0.5 * r - 0.418688 * g - 0.081312 * b;
            }
            u_plane[y * (w / 2) + x] = (u / 4.0).round().clamp(0.0, 255.0) as u8;
            v_plane[y * (w / 2) + x] = (v / 4.0).round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(width: usize, height: usize, value: u8) -> Rgb {
        Rgb {
            width,
            height,
            pixels: vec![value; width * height * 3],
        }
    }

    #[test]
    fn a_video_background_shows_its_frames_in_turn_and_must_keep_one_size() {
        let patch = Patch {
            water: [60.0; 3],
            image: flat(30, 30, 60),
            object: (10.0, 10.0, 10.0, 10.0),
            category: 1,
        };
        let params = Params {
            frames: 3,
            objects: 0,
            wave_px: 0.0,
            ..Params::default()
        };
        let video = vec![flat(400, 300, 40), flat(400, 300, 90)];
        let composite = Composite::new(params.clone(), video, vec![patch.clone()]).unwrap();
        let grey = |t: u32| composite.frame(t).0.pixels[0];
        assert_eq!([grey(0), grey(1), grey(2)], [40, 90, 40]);
        let sizes = vec![flat(400, 300, 40), flat(402, 300, 90)];
        assert!(Composite::new(params.clone(), sizes, vec![patch.clone()]).is_err());
        assert!(Composite::new(params, Vec::new(), vec![patch]).is_err());
    }

    #[test]
    fn objects_are_pasted_where_their_boxes_say_and_move_with_the_camera() {
        // A bright object on darker, rippled water (a checkerboard of 40 and 80), pasted
        // on flat water of another tone.
        let mut object = flat(30, 30, 60);
        for y in 0..30 {
            for x in 0..30 {
                let inside = (10..20).contains(&x) && (10..20).contains(&y);
                let value = if inside {
                    250
                } else {
                    40 + 40 * ((x + y) % 2) as u8
                };
                object.pixels[(y * 30 + x) * 3..(y * 30 + x) * 3 + 3].fill(value);
            }
        }
        let patch = Patch {
            water: border_mean(&object),
            image: object,
            object: (10.0, 10.0, 10.0, 10.0),
            category: 1,
        };
        let params = Params {
            frames: 4,
            objects: 3,
            wave_px: 0.0,
            object_scale: (1.0, 1.0),
            ..Params::default()
        };
        let composite = Composite::new(params, vec![flat(800, 600, 100)], vec![patch]).unwrap();
        let (first, boxes) = composite.frame(0);
        assert!(!boxes.is_empty());
        for b in &boxes {
            // The box's centre is bright, its surroundings are the background's water.
            let (cx, cy) = ((b.x + b.w / 2.0) as usize, (b.y + b.h / 2.0) as usize);
            let at = |x: usize, y: usize| first.pixels[(y * first.width + x) * 3];
            assert!(at(cx, cy) > 200, "{b:?}: {}", at(cx, cy));
            // None of the patch's own water comes with it beyond the soft edge (at most
            // 4 patch pixels, at a zoom of at most 1.25).
            for outside in [(b.x + b.w + 6.0) as usize, (b.x + b.w + 12.0) as usize] {
                if outside < first.width {
                    assert_eq!(at(outside, cy), 100, "{b:?}");
                }
            }
            let above = (b.y - 6.0) as usize;
            if b.y >= 6.0 {
                assert_eq!(at(cx, above), 100, "{b:?}");
            }
        }
        // The camera pans by (3, 1.5) px per frame: an object moves the other way, give or
        // take its drift (at most 0.4 px per frame) and bobbing.
        let (_, later) = composite.frame(2);
        let shift = later[0].x - boxes[0].x;
        assert!((-6.0 - 1.5..=-6.0 + 1.5).contains(&shift), "{shift}");
    }

    #[test]
    fn saturation_zero_pastes_the_brightness_on_the_waters_colour() {
        // A red object on grey water, pasted on blue-green water: at saturation 1 the
        // object keeps its colour; at 0 its pixels are the water's colour plus one
        // brightness step in every channel (the red's luma over the grey).
        let mut object = flat(30, 30, 60);
        for y in 10..20 {
            for x in 10..20 {
                object.pixels[(y * 30 + x) * 3..][..3].copy_from_slice(&[220, 60, 60]);
            }
        }
        let patch = Patch {
            water: border_mean(&object),
            image: object,
            object: (10.0, 10.0, 10.0, 10.0),
            category: 1,
        };
        let mut water = flat(800, 600, 0);
        for pixel in water.pixels.chunks_exact_mut(3) {
            pixel.copy_from_slice(&[40, 90, 110]);
        }
        let centre_of = |saturation: f32| {
            let params = Params {
                frames: 1,
                objects: 1,
                wave_px: 0.0,
                object_scale: (1.0, 1.0),
                saturation,
                ..Params::default()
            };
            let composite =
                Composite::new(params, vec![water.clone()], vec![patch.clone()]).unwrap();
            let (frame, boxes) = composite.frame(0);
            let b = &boxes[0];
            let (cx, cy) = ((b.x + b.w / 2.0) as usize, (b.y + b.h / 2.0) as usize);
            let at = (cy * frame.width + cx) * 3;
            [0, 1, 2].map(|c| frame.pixels[at + c] as f32)
        };
        // (The object's bobbing scales its difference by up to 4%.)
        let coloured = centre_of(1.0);
        assert!(
            coloured[0] > 180.0 && coloured[1..] == [90.0, 110.0],
            "{coloured:?}"
        );
        let grey = centre_of(0.0);
        let steps = [0, 1, 2].map(|c| grey[c] - [40.0, 90.0, 110.0][c]);
        let luma = 0.299 * 160.0;
        for step in steps {
            assert!((step - luma).abs() <= 0.04 * luma + 1.0, "{grey:?}");
            assert!((step - steps[0]).abs() <= 1.0, "{grey:?}");
        }
    }

    #[test]
    fn the_backgrounds_own_objects_are_labelled_where_the_camera_shows_them() {
        // A bright 20 x 10 boat in the window at (200, 100), no object pasted, no waves.
        let mut background = flat(800, 600, 100);
        for y in 100..110 {
            for x in 200..220 {
                background.pixels[(y * 800 + x) * 3..(y * 800 + x) * 3 + 3].fill(240);
            }
        }
        let boat = Truth {
            x: 200.0,
            y: 100.0,
            w: 20.0,
            h: 10.0,
            category: 2,
        };
        let params = Params {
            frames: 6,
            objects: 0,
            wave_px: 0.0,
            background_objects: vec![boat],
            ..Params::default()
        };
        let patch = Patch {
            water: [100.0; 3],
            image: flat(8, 8, 100),
            object: (2.0, 2.0, 4.0, 4.0),
            category: 1,
        };
        let composite = Composite::new(params, vec![background], vec![patch]).unwrap();
        for t in [0, 5] {
            let (frame, boxes) = composite.frame(t);
            assert_eq!(boxes.len(), 1);
            let b = boxes[0];
            assert_eq!(
                (b.w, b.h, b.category),
                (10.0, 5.0, 2),
                "half size at scale 0.5"
            );
            // Bright inside the box, the water's tone just outside it.
            let at = |x: f32, y: f32| frame.pixels[(y as usize * frame.width + x as usize) * 3];
            assert!(at(b.x + 1.0, b.y + 1.0) > 200 && at(b.x + b.w - 1.5, b.y + b.h - 1.5) > 200);
            assert_eq!(at(b.x - 2.0, b.y + 2.0), 100);
            assert_eq!(at(b.x + 2.0, b.y + b.h + 1.0), 100);
        }
        // The camera pans by (3, 1.5) px per frame: the boat moves the other way.
        let (x0, x5) = (composite.frame(0).1[0].x, composite.frame(5).1[0].x);
        assert_eq!(x5 - x0, -15.0);
    }

    #[test]
    fn i420_of_grey_is_grey_with_neutral_chroma() {
        let yuv = rgb_to_i420(&flat(4, 2, 90));
        assert_eq!(yuv, [90, 90, 90, 90, 90, 90, 90, 90, 128, 128, 128, 128]);
    }
}
