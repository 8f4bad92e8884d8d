//! Y4M (YUV4MPEG2), the codec world's raw video format: 8-bit 4:2:0 and mono.

use std::io::{self, BufRead, Read, Write};

/// Chroma layout of a Y4M stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Chroma {
    /// 4:2:0 (C420, C420jpeg, C420mpeg2, C420paldv).
    Yuv420,
    /// Luma only (Cmono).
    Mono,
}

/// A stream's header.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Chroma layout.
    pub chroma: Chroma,
    /// Frame rate numerator and denominator.
    pub fps: (u32, u32),
}

impl Header {
    /// Bytes of one frame's pixels.
    pub fn frame_bytes(&self) -> usize {
        let luma = self.width as usize * self.height as usize;
        match self.chroma {
            Chroma::Mono => luma,
            Chroma::Yuv420 => {
                luma + 2 * (self.width as usize).div_ceil(2) * (self.height as usize).div_ceil(2)
            }
        }
    }
}

fn invalid(message: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, message)
}

/// Reads frames from a Y4M stream.
pub struct Reader<R> {
    input: R,
    header: Header,
}

/// Longest header or frame line accepted.
const MAX_LINE: usize = 4096;

fn read_line<R: BufRead>(input: &mut R) -> io::Result<Option<Vec<u8>>> {
    let mut line = Vec::new();
    let read = input
        .by_ref()
        .take(MAX_LINE as u64)
        .read_until(b'\n', &mut line)?;
    if read == 0 {
        return Ok(None);
    }
    if line.last() != Some(&b'\n') {
        return Err(invalid(
            "Y4M line without an end (truncated or too long)".into(),
        ));
    }
    line.pop();
    Ok(Some(line))
}

impl<R: BufRead> Reader<R> {
    /// Parses the stream header.
    pub fn new(mut input: R) -> io::Result<Self> {
        let line = read_line(&mut input)?.ok_or_else(|| invalid("empty file, not Y4M".into()))?;
        let text = String::from_utf8(line).map_err(|_| invalid("Y4M header is not text".into()))?;
        let mut tokens = text.split(' ');
        if tokens.next() != Some("YUV4MPEG2") {
            return Err(invalid("not a Y4M file (no YUV4MPEG2 signature)".into()));
        }
        let (mut width, mut height, mut chroma, mut fps) = (0u32, 0u32, Chroma::Yuv420, (30, 1));
        for token in tokens.filter(|t| !t.is_empty()) {
            // The tag is the first character (which may be any UTF-8 character).
            let mut chars = token.chars();
            let tag = chars.next();
            let value = chars.as_str();
            match tag {
                Some('W') => {
                    width = value
                        .parse()
                        .map_err(|_| invalid(format!("bad width {value:?}")))?
                }
                Some('H') => {
                    height = value
                        .parse()
                        .map_err(|_| invalid(format!("bad height {value:?}")))?
                }
                Some('C') => {
                    chroma = if value.starts_with("mono") {
                        Chroma::Mono
                    } else if value.starts_with("420") {
                        Chroma::Yuv420
                    } else {
                        return Err(invalid(format!(
                            "unsupported chroma C{value}: only 4:2:0 and mono"
                        )));
                    }
                }
                Some('F') => {
                    let mut parts = value.split(':').map(|p| p.parse::<u32>());
                    if let (Some(Ok(n)), Some(Ok(d))) = (parts.next(), parts.next()) {
                        if n > 0 && d > 0 {
                            fps = (n, d);
                        }
                    }
                }
                _ => {}
            }
        }
        if width == 0 || height == 0 || width > 16384 || height > 16384 {
            return Err(invalid(format!(
                "Y4M size {width}x{height} is missing or out of range"
            )));
        }
        Ok(Self {
            input,
            header: Header {
                width,
                height,
                chroma,
                fps,
            },
        })
    }

    /// The stream's header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// Reads the next frame into `pixels` (resized to [`Header::frame_bytes`]); `false`
    /// at the end of the stream.
    pub fn read_frame(&mut self, pixels: &mut Vec<u8>) -> io::Result<bool> {
        let Some(line) = read_line(&mut self.input)? else {
            return Ok(false);
        };
        if !line.starts_with(b"FRAME") {
            return Err(invalid("expected a FRAME line".into()));
        }
        pixels.resize(self.header.frame_bytes(), 0);
        self.input
            .read_exact(pixels)
            .map_err(|e| invalid(format!("truncated frame: {e}")))?;
        Ok(true)
    }
}

/// Writes a Y4M stream.
pub struct Writer<W> {
    output: W,
    frame_bytes: usize,
}

impl<W: Write> Writer<W> {
    /// Writes the header.
    pub fn new(mut output: W, header: &Header) -> io::Result<Self> {
        let chroma = match header.chroma {
            Chroma::Yuv420 => "C420jpeg",
            Chroma::Mono => "Cmono",
        };
        writeln!(
            output,
            "YUV4MPEG2 W{} H{} F{}:{} Ip A1:1 {chroma}",
            header.width, header.height, header.fps.0, header.fps.1
        )?;
        Ok(Self {
            output,
            frame_bytes: header.frame_bytes(),
        })
    }

    /// Writes one frame (`Y`, then `U` and `V` for 4:2:0).
    pub fn write_frame(&mut self, pixels: &[u8]) -> io::Result<()> {
        if pixels.len() != self.frame_bytes {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "frame has {} bytes, {} expected",
                    pixels.len(),
                    self.frame_bytes
                ),
            ));
        }
        self.output.write_all(b"FRAME\n")?;
        self.output.write_all(pixels)
    }

    /// Flushes and returns the output.
    pub fn finish(mut self) -> io::Result<W> {
        self.output.flush()?;
        Ok(self.output)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_frames() {
        let header = Header {
            width: 4,
            height: 2,
            chroma: Chroma::Yuv420,
            fps: (25, 1),
        };
        let mut writer = Writer::new(Vec::new(), &header).unwrap();
        let frames = [vec![1u8; 12], vec![2u8; 12]];
        for frame in &frames {
            writer.write_frame(frame).unwrap();
        }
        let bytes = writer.finish().unwrap();
        let mut reader = Reader::new(&bytes[..]).unwrap();
        assert_eq!(reader.header(), &header);
        let mut pixels = Vec::new();
        for frame in &frames {
            assert!(reader.read_frame(&mut pixels).unwrap());
            assert_eq!(&pixels, frame);
        }
        assert!(!reader.read_frame(&mut pixels).unwrap());
    }

    #[test]
    fn a_header_token_starting_with_a_multibyte_character_is_ignored() {
        // Found by the `readers` fuzz target: this panicked (split inside a character).
        let mut data = b"YUV4MPEG2 \xd5\xbcg W2 H2 Cmono\nFRAME\n".to_vec(); // 'ռ' is d5 bc
        data.extend_from_slice(&[1, 2, 3, 4]);
        let mut reader = Reader::new(&data[..]).unwrap();
        let mut pixels = Vec::new();
        assert!(reader.read_frame(&mut pixels).unwrap());
        assert_eq!(pixels, [1, 2, 3, 4]);
    }

    #[test]
    fn rejects_bad_streams() {
        assert!(Reader::new(&b""[..]).is_err());
        assert!(Reader::new(&b"P6 4 4\n"[..]).is_err());
        assert!(Reader::new(&b"YUV4MPEG2 W4 H0\n"[..]).is_err());
        assert!(Reader::new(&b"YUV4MPEG2 W4 H4 C444\n"[..]).is_err());
        let mut reader = Reader::new(&b"YUV4MPEG2 W4 H2 Cmono\nFRAME\n1234"[..]).unwrap();
        assert!(reader.read_frame(&mut Vec::new()).is_err());
        let mut reader = Reader::new(&b"YUV4MPEG2 W4 H2 Cmono\nJUNK\n"[..]).unwrap();
        assert!(reader.read_frame(&mut Vec::new()).is_err());
    }
}
