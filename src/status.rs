//! Status codes and error messages that never allocate.
//!
//! Every failure in the library is an [`Error`]: a status code (one of the
//! `MROI_ERROR_*` constants of the C API) and a message formatted into a fixed
//! buffer, so that reporting an error on the per-frame path touches no heap.

use core::fmt;

/// Longest error message kept, in bytes (without the terminating NUL).
pub const MESSAGE_CAPACITY: usize = 255;

/// A NUL-terminated message in a fixed buffer; longer messages are cut at a
/// character boundary.
#[derive(Clone, Copy)]
pub struct MessageBuf {
    bytes: [u8; MESSAGE_CAPACITY + 1],
    len: usize,
}

impl MessageBuf {
    /// An empty message.
    pub const fn new() -> Self {
        Self {
            bytes: [0; MESSAGE_CAPACITY + 1],
            len: 0,
        }
    }

    /// Replaces the message with the formatted arguments.
    pub fn set(&mut self, args: fmt::Arguments<'_>) {
        self.len = 0;
        self.bytes[0] = 0;
        // Writing into a fixed buffer cannot fail; overflow is cut silently.
        let _ = fmt::write(self, args);
    }

    /// The message as text.
    pub fn as_str(&self) -> &str {
        // Only whole UTF-8 characters are ever appended.
        core::str::from_utf8(&self.bytes[..self.len]).unwrap_or("")
    }

    /// The message with its terminating NUL, for C callers.
    pub fn as_c_bytes(&self) -> &[u8] {
        &self.bytes[..=self.len]
    }
}

impl Default for MessageBuf {
    fn default() -> Self {
        Self::new()
    }
}

impl fmt::Write for MessageBuf {
    fn write_str(&mut self, text: &str) -> fmt::Result {
        for ch in text.chars() {
            let mut utf8 = [0u8; 4];
            let encoded = ch.encode_utf8(&mut utf8).as_bytes();
            if self.len + encoded.len() > MESSAGE_CAPACITY {
                break;
            }
            self.bytes[self.len..self.len + encoded.len()].copy_from_slice(encoded);
            self.len += encoded.len();
        }
        self.bytes[self.len] = 0;
        Ok(())
    }
}

impl fmt::Debug for MessageBuf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

/// A failed call: the C status code and a human-readable message.
#[derive(Clone, Copy)]
pub struct Error {
    /// One of the negative `MROI_ERROR_*` codes.
    pub status: i32,
    /// What went wrong, for `mroi_last_error`.
    pub message: MessageBuf,
}

impl Error {
    /// An error with a formatted message.
    pub fn new(status: i32, args: fmt::Arguments<'_>) -> Self {
        let mut message = MessageBuf::new();
        message.set(args);
        Self { status, message }
    }
}

impl fmt::Debug for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Error({}: {})", self.status, self.message.as_str())
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.message.as_str())
    }
}

impl std::error::Error for Error {}

/// Builds an [`Error`] from a status code and a format string, without allocating.
#[macro_export]
#[doc(hidden)]
macro_rules! error {
    ($status:expr, $($arg:tt)+) => {
        $crate::status::Error::new($status, format_args!($($arg)+))
    };
}

/// Result of a library operation.
pub type Result<T> = core::result::Result<T, Error>;

/// Status codes shared by the Rust core and the C API.
pub mod code {
    /// Success.
    pub const OK: i32 = 0;
    /// A required pointer argument was NULL.
    pub const NULL_POINTER: i32 = -1;
    /// An argument or configuration value is out of its documented range.
    pub const INVALID_ARGUMENT: i32 = -2;
    /// `struct_size` does not describe a structure this library understands.
    pub const STRUCT_SIZE: i32 = -3;
    /// A pixel format or detector value that this library does not know.
    pub const UNSUPPORTED: i32 = -4;
    /// The frame's format or size differs from the configuration.
    pub const FRAME_MISMATCH: i32 = -5;
    /// A stride is smaller than a row of the plane, or the plane is too large.
    pub const BAD_STRIDE: i32 = -6;
    /// The caller's output array is too small; the needed count was written.
    pub const CAPACITY: i32 = -7;
    /// The horizon of the last frame is unknown (no attitude or no focal length).
    pub const NO_HORIZON: i32 = -8;
    /// An earlier internal failure poisoned the context; destroy it.
    pub const POISONED: i32 = -9;
    /// An internal failure (a caught panic); the context is now poisoned.
    pub const INTERNAL: i32 = -10;
    /// Memory for the context could not be reserved.
    pub const OUT_OF_MEMORY: i32 = -11;
    /// The model is missing, unreadable, outside the supported family, or does not
    /// match the configuration.
    pub const MODEL: i32 = -12;
    /// The GPU backend hook failed or broke its contract.
    pub const BACKEND: i32 = -13;
}

/// Reserves a zero-filled vector of `len` elements, reporting failure instead of aborting.
pub fn try_alloc<T: Clone + Default>(len: usize, what: &str) -> Result<Vec<T>> {
    let mut buffer = Vec::new();
    buffer.try_reserve_exact(len).map_err(|_| {
        error!(
            code::OUT_OF_MEMORY,
            "cannot reserve {len} elements for {what}"
        )
    })?;
    buffer.resize(len, T::default());
    Ok(buffer)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_is_cut_at_capacity_and_stays_nul_terminated() {
        let long = "é".repeat(300);
        let mut message = MessageBuf::new();
        message.set(format_args!("{long}"));
        assert!(message.as_str().len() <= MESSAGE_CAPACITY);
        assert_eq!(message.as_str().chars().count(), MESSAGE_CAPACITY / 2);
        assert_eq!(*message.as_c_bytes().last().unwrap(), 0);
    }

    #[test]
    fn error_macro_formats_arguments() {
        let err = error!(code::INVALID_ARGUMENT, "width {} too small", 3);
        assert_eq!(err.status, code::INVALID_ARGUMENT);
        assert_eq!(err.message.as_str(), "width 3 too small");
    }

    #[test]
    fn try_alloc_reports_impossible_sizes() {
        let err = try_alloc::<u64>(usize::MAX / 4, "test").unwrap_err();
        assert_eq!(err.status, code::OUT_OF_MEMORY);
    }
}
