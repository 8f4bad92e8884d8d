//! The C backend hook (`mroi_backend`) as one implementation of the core's
//! [`Backend`] trait: the slices the core lends become the raw pointers the vendor's
//! functions take, and their statuses become errors.

use core::ffi::c_void;

use super::types::*;
use crate::backend::{Backend, ElementType, Tensor, TensorDesc, TensorMut};
use crate::error;
use crate::error::Result;

impl From<&TensorDesc> for mroi_tensor_desc {
    fn from(desc: &TensorDesc) -> Self {
        Self {
            element_type: match desc.element_type {
                ElementType::F32 => MROI_TENSOR_F32,
                ElementType::F16 => MROI_TENSOR_F16,
            },
            rank: 4,
            shape: desc.shape,
        }
    }
}

/// A caller's `mroi_backend`, checked; `destroy` runs on drop after a successful `init`.
pub struct CBackend {
    element_type: ElementType,
    user_data: *mut c_void,
    init: InitFn,
    infer: InferFn,
    destroy: Option<DestroyFn>,
    initialized: bool,
}

/// `mroi_backend.init`.
type InitFn = unsafe extern "C" fn(
    *mut c_void,
    *const mroi_tensor_desc,
    *const mroi_tensor_desc,
    *const u8,
    usize,
) -> mroi_status;
/// `mroi_backend.infer`.
type InferFn = unsafe extern "C" fn(*mut c_void, *const c_void, *mut c_void) -> mroi_status;
/// `mroi_backend.destroy`.
type DestroyFn = unsafe extern "C" fn(*mut c_void);

// SAFETY: the C API documents that a context, and so its backend, is used by one thread
// at a time; the vendor's functions are called only from the thread that calls the
// library, never from two at once.
unsafe impl Send for CBackend {}

impl CBackend {
    /// The backend that `backend` describes (copied), checked: its size, element type
    /// and the two required functions.
    ///
    /// # Safety
    /// `backend` points to a readable `mroi_backend` whose functions follow its
    /// documented contract.
    pub unsafe fn new(backend: &mroi_backend) -> Result<Self> {
        if (backend.struct_size as usize) < core::mem::size_of::<mroi_backend>() {
            return Err(error!(
                StructSize,
                "mroi_backend.struct_size = {} is smaller than {}",
                backend.struct_size,
                core::mem::size_of::<mroi_backend>()
            ));
        }
        let element_type = match backend.element_type {
            MROI_TENSOR_F32 => ElementType::F32,
            MROI_TENSOR_F16 => ElementType::F16,
            other => return Err(error!(Unsupported, "unknown backend element type {other}")),
        };
        let (Some(init), Some(infer)) = (backend.init, backend.infer) else {
            return Err(error!(
                NullPointer,
                "mroi_backend.init and .infer must be set"
            ));
        };
        Ok(Self {
            element_type,
            user_data: backend.user_data,
            init,
            infer,
            destroy: backend.destroy,
            initialized: false,
        })
    }
}

impl Backend for CBackend {
    fn element_type(&self) -> ElementType {
        self.element_type
    }

    fn init(&mut self, input: &TensorDesc, output: &TensorDesc, model: &[u8]) -> Result<()> {
        let (input, output) = (
            mroi_tensor_desc::from(input),
            mroi_tensor_desc::from(output),
        );
        // SAFETY: the vendor's function; the descriptions and the model outlive the call.
        let status =
            unsafe { (self.init)(self.user_data, &input, &output, model.as_ptr(), model.len()) };
        if status != MROI_OK {
            return Err(error!(Backend, "backend init returned {status}"));
        }
        self.initialized = true;
        Ok(())
    }

    fn infer(&mut self, input: Tensor<'_>, output: TensorMut<'_>) -> Result<()> {
        let (input, output): (*const c_void, *mut c_void) = match (input, output) {
            (Tensor::F32(i), TensorMut::F32(o)) => (i.as_ptr().cast(), o.as_mut_ptr().cast()),
            (Tensor::F16(i), TensorMut::F16(o)) => (i.as_ptr().cast(), o.as_mut_ptr().cast()),
            _ => return Err(error!(Internal, "backend tensors of two element types")),
        };
        // SAFETY: both tensors have the sizes given to init, and outlive the call.
        let status = unsafe { (self.infer)(self.user_data, input, output) };
        if status != MROI_OK {
            return Err(error!(
                Backend,
                "backend infer returned {status}; the frame was not taken"
            ));
        }
        Ok(())
    }
}

impl Drop for CBackend {
    fn drop(&mut self) {
        if let (true, Some(destroy)) = (self.initialized, self.destroy) {
            // SAFETY: called once, after a successful init.
            unsafe { destroy(self.user_data) };
        }
    }
}
