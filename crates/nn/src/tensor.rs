//! A dense f32 tensor: a shape and row-major data. Nothing more is needed by the networks
//! of this project; views and broadcasting are handled by the ops themselves.
use serde::{Deserialize, Serialize};

/// Row-major f32 tensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl Tensor {
    /// Wraps data, checking that its length matches the shape.
    pub fn new(shape: &[usize], data: Vec<f32>) -> Self {
        let n: usize = shape.iter().product();
        assert_eq!(n, data.len(), "tensor data of length {} for shape {shape:?}", data.len());
        Tensor { shape: shape.to_vec(), data }
    }

    /// A tensor of zeros.
    pub fn zeros(shape: &[usize]) -> Self {
        Tensor { shape: shape.to_vec(), data: vec![0.0; shape.iter().product()] }
    }

    /// A scalar (shape `[1]`).
    pub fn scalar(v: f32) -> Self {
        Tensor { shape: vec![1], data: vec![v] }
    }

    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.data.len()
    }

    /// Size of dimension `i` (negative counts from the end).
    pub fn dim(&self, i: isize) -> usize {
        let i = if i < 0 { self.shape.len() as isize + i } else { i };
        self.shape[i as usize]
    }

    /// The same data under another shape with the same number of elements.
    pub fn reshaped(mut self, shape: &[usize]) -> Self {
        assert_eq!(shape.iter().product::<usize>(), self.data.len(), "reshape {:?} → {shape:?}", self.shape);
        self.shape = shape.to_vec();
        self
    }

    /// The only value of a one-element tensor.
    pub fn item(&self) -> f32 {
        assert_eq!(self.data.len(), 1, "item() of a tensor of shape {:?}", self.shape);
        self.data[0]
    }

    /// `self += other`, element-wise (same shape).
    pub fn add_assign(&mut self, other: &Tensor) {
        assert_eq!(self.data.len(), other.data.len(), "add_assign {:?} += {:?}", self.shape, other.shape);
        self.data.iter_mut().zip(&other.data).for_each(|(a, b)| *a += b);
    }

    /// True when every value is finite.
    pub fn is_finite(&self) -> bool {
        self.data.iter().all(|v| v.is_finite())
    }
}
