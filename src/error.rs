//! Errors that never allocate.
//!
//! Every failure in the library is an [`Error`]: what kind of failure it is
//! ([`ErrorKind`]; the C API turns each kind into its `MROI_ERROR_*` status) and a
//! message formatted into a fixed buffer, so that reporting an error on the per-frame
//! path touches no heap.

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

/// What kind of failure an [`Error`] is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorKind {
    /// A required pointer argument was NULL (C callers only).
    NullPointer,
    /// An argument or configuration value is out of its documented range.
    InvalidArgument,
    /// A structure's declared size is not one this library understands (C callers only).
    StructSize,
    /// A pixel format, detector or element type that this library does not know.
    Unsupported,
    /// The frame's format or size differs from the configuration.
    FrameMismatch,
    /// A stride is smaller than a row of the plane, or the plane is too large.
    BadStride,
    /// The caller's output array is too small.
    Capacity,
    /// The horizon of the last frame is unknown (no attitude or no focal length).
    NoHorizon,
    /// An earlier internal failure poisoned the context.
    Poisoned,
    /// An internal failure (a caught panic).
    Internal,
    /// Memory could not be reserved.
    OutOfMemory,
    /// The model is missing, unreadable, outside the supported family, or does not
    /// match the configuration.
    Model,
    /// The GPU backend failed or broke its contract.
    Backend,
}

/// A failed call: its kind and a human-readable message.
#[derive(Clone, Copy)]
pub struct Error {
    /// What kind of failure.
    pub kind: ErrorKind,
    /// What went wrong, for people (the C API keeps it for its last-error call).
    pub message: MessageBuf,
}

impl Error {
    /// An error with a formatted message.
    pub fn new(kind: ErrorKind, args: fmt::Arguments<'_>) -> Self {
        let mut message = MessageBuf::new();
        message.set(args);
        Self { kind, message }
    }
}

impl fmt::Debug for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Error({:?}: {})", self.kind, self.message.as_str())
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.message.as_str())
    }
}

impl std::error::Error for Error {}

/// Builds an [`Error`] of an [`ErrorKind`] (named without its path) from a format
/// string, without allocating: `error!(Model, "cannot read {path}")`.
#[macro_export]
#[doc(hidden)]
macro_rules! error {
    ($kind:ident, $($arg:tt)+) => {
        $crate::error::Error::new($crate::error::ErrorKind::$kind, format_args!($($arg)+))
    };
}

/// Result of a library operation.
pub type Result<T> = core::result::Result<T, Error>;

/// Element types whose all-zero bytes are a valid value, equal to their default.
///
/// # Safety
/// Every implementor has no padding and no invalid bit pattern of all zeros, and
/// `T::default()` is the all-zero value.
pub unsafe trait Zeroable: Copy + Default {}

/// Declares [`Zeroable`] for types whose zero bytes are their zero (and default) value.
macro_rules! zeroable {
    ($($t:ty),*) => {
        // SAFETY: plain integers, IEEE floats (half precision too) and bool, and arrays
        // of them: no padding, and zero bytes are 0, +0.0 and false.
        $(unsafe impl Zeroable for $t {})*
    };
}
zeroable!(u8, u16, u32, u64, usize, i8, i16, i32, i64);
zeroable!(f32, f64, bool, half::f16, [u32; 2], [f64; 4]);

/// Reserves a zero-filled vector of `len` elements, reporting failure instead of
/// aborting. The memory comes zeroed from the allocator (`calloc`): a large buffer is
/// fresh pages from the kernel, which cost nothing until first written, so create does
/// not write every buffer once only to have the first frame write it again.
pub fn try_alloc<T: Zeroable>(len: usize, what: &str) -> Result<Vec<T>> {
    let fail = || error!(OutOfMemory, "cannot reserve {len} elements for {what}");
    let layout = std::alloc::Layout::array::<T>(len).map_err(|_| fail())?;
    if layout.size() == 0 {
        return Ok(vec![T::default(); len]); // nothing to allocate
    }
    // SAFETY: the layout's size is not zero.
    let pointer = unsafe { std::alloc::alloc_zeroed(layout) }.cast::<T>();
    if pointer.is_null() {
        return Err(fail());
    }
    // SAFETY: allocated by the global allocator with the layout of `len` elements of
    // `T` (capacity = length = len), and all-zero bytes are valid values of `T`.
    Ok(unsafe { Vec::from_raw_parts(pointer, len, len) })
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
        let err = error!(InvalidArgument, "width {} too small", 3);
        assert_eq!(err.kind, ErrorKind::InvalidArgument);
        assert_eq!(err.message.as_str(), "width 3 too small");
    }

    #[test]
    fn try_alloc_gives_zeros_of_the_length_asked() {
        // Large (fresh pages), small (from the heap) and empty, the first written and
        // dropped so that the next may reuse its memory.
        for len in [3 << 20, 1000, 0] {
            let mut floats = try_alloc::<f32>(len, "test").unwrap();
            assert_eq!((floats.len(), floats.capacity()), (len, len));
            assert!(floats.iter().all(|v| v.to_bits() == 0));
            floats.iter_mut().for_each(|v| *v = 1.5);
            drop(floats);
            let pairs = try_alloc::<[u32; 2]>(len, "test").unwrap();
            assert!(pairs.iter().all(|p| *p == [0, 0]));
        }
    }

    #[test]
    fn try_alloc_reports_impossible_sizes() {
        let err = try_alloc::<u64>(usize::MAX / 4, "test").unwrap_err();
        assert_eq!(err.kind, ErrorKind::OutOfMemory);
    }
}
