//! Moving small tensors between the device and the host.

use burn::prelude::*;

/// Copies a float tensor to the host as `f32` (casting other float dtypes).
///
/// # Panics
/// Only if the backend cannot read back a float tensor, which is a backend failure rather than a
/// property of the input.
pub fn to_f32<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    match t.into_data().try_into_vec_as::<f32>() {
        Ok(v) => v,
        Err(e) => panic!("reading a float tensor back from the device failed: {e:?}"),
    }
}

/// Uploads host `f32` values as a float tensor of the given shape.
pub fn from_f32<const D: usize>(values: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// Uploads host indices as an `Int` tensor of the given shape.
pub fn from_i64<const D: usize>(
    values: Vec<i64>,
    shape: [usize; D],
    device: &Device,
) -> Tensor<D, Int> {
    Tensor::from_data(TensorData::new(values, shape), device)
}
