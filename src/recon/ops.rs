//! Fused tensor ops with hand-written backward passes for the implicit-surface networks on burn's Flex
//! backend: softplus, and softplus carrying forward-mode tangents, each one pass over memory.
//!
//! burn's builtin softplus is about seven separate element-wise ops (rust-ml-stack section 3); fusing it,
//! and the tangents' `t * sigmoid(beta z)`, is most of what brings a training step near PyTorch's.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Dispatch, Flex, backend_extension, tensor::FloatTensor};
use burn::prelude::*;
use burn::tensor::TensorData;
use rayon::prelude::*;

/// Elements per rayon task: large enough to amortize scheduling, small enough to split a layer.
const CHUNK: usize = 16 * 1024;
/// `exp` arguments below this are clamped: exp(-40) is already far below f32 resolution next to 1, and
/// smaller values turn denormal, which costs about a hundred cycles per element on x86.
const EXP_FLOOR: f32 = -40.0;

#[backend_extension(Autodiff, Flex)]
pub trait FusedOps: burn::backend::Backend {
    /// `softplus_beta(x) = ln(1 + exp(beta x)) / beta`, element-wise.
    fn fused_softplus(x: FloatTensor<Self>, beta: f32) -> FloatTensor<Self>;
    /// The vector-Jacobian product of `fused_softplus`: `g * sigmoid(beta x)`.
    fn fused_softplus_backward(x: FloatTensor<Self>, grad: FloatTensor<Self>, beta: f32)
    -> FloatTensor<Self>;
    /// A layer's bias and activation with forward-mode tangents. `y` stacks row blocks of `rows` rows:
    /// block 0 holds `x W`, blocks 1.. the tangents `dx W`; the bias (one per column) joins block 0 only.
    /// Out: `[softplus(z); dz * sigmoid(beta z)]` with `z = x W + bias`.
    fn fused_softplus_tangent(
        y: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        rows: usize,
        beta: f32,
    ) -> FloatTensor<Self>;
    /// The sums over rows of the first `rows` rows: the bias gradient from the gradient of `y`.
    fn fused_leading_row_sum(grad_y: FloatTensor<Self>, rows: usize) -> FloatTensor<Self>;
    /// The vector-Jacobian product of `fused_softplus_tangent` with respect to `y`.
    fn fused_softplus_tangent_backward(
        y: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        rows: usize,
        beta: f32,
    ) -> FloatTensor<Self>;
}

fn sigmoid(beta: f32, x: f32) -> f32 {
    1.0 / (1.0 + (-beta * x).max(EXP_FLOOR).exp())
}

fn softplus(beta: f32, x: f32) -> f32 {
    // ln(1 + e^{bx}) / b = max(x, 0) + ln(1 + e^{-|bx|}) / b, which never overflows.
    let bx = beta * x;
    x.max(0.0) + (-bx.abs()).max(EXP_FLOOR).exp().ln_1p() / beta
}

fn contiguous(x: FlexTensor) -> FlexTensor {
    if x.as_slice::<f32>().is_some() {
        x
    } else {
        x.to_contiguous()
    }
}

/// The tensor's f32 values in row-major order (a contiguous copy when it is a strided view).
fn values(x: &FlexTensor) -> (Vec<usize>, std::borrow::Cow<'_, [f32]>) {
    let shape = x.layout().shape().to_vec();
    match x.as_slice::<f32>() {
        Some(s) => (shape, std::borrow::Cow::Borrowed(s)),
        None => {
            let c = x.to_contiguous();
            let v = c.as_slice::<f32>().map(<[f32]>::to_vec).unwrap_or_default();
            (shape, std::borrow::Cow::Owned(v))
        }
    }
}

fn from_vec(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

/// Applies `f(i, x_i)` element-wise in parallel chunks.
fn map_indexed(x: &[f32], f: impl Fn(usize, f32) -> f32 + Sync) -> Vec<f32> {
    let mut out = vec![0f32; x.len()];
    out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, o)| {
        let base = c * CHUNK;
        for (k, v) in o.iter_mut().enumerate() {
            *v = f(base + k, x[base + k]);
        }
    });
    out
}

/// Width of a 2-d tensor's rows (1 for a vector).
fn row_width(shape: &[usize]) -> usize {
    if shape.len() >= 2 {
        shape[1..].iter().product()
    } else {
        1
    }
}

impl FusedOps for Flex {
    fn fused_softplus(x: FlexTensor, beta: f32) -> FlexTensor {
        let x = contiguous(x);
        let (shape, xs) = values(&x);
        from_vec(map_indexed(&xs, |_, v| softplus(beta, v)), shape)
    }

    fn fused_softplus_backward(x: FlexTensor, grad: FlexTensor, beta: f32) -> FlexTensor {
        let (shape, xs) = values(&x);
        let (_, gs) = values(&grad);
        from_vec(map_indexed(&xs, |i, v| gs[i] * sigmoid(beta, v)), shape)
    }

    fn fused_softplus_tangent(y: FlexTensor, bias: FlexTensor, rows: usize, beta: f32) -> FlexTensor {
        let (shape, ys) = values(&y);
        let (_, bs) = values(&bias);
        let width = row_width(&shape);
        let primal = rows * width;
        let z = |i: usize| ys[i % primal] + bs[i % width];
        let out = map_indexed(&ys, |i, v| {
            if i < primal {
                softplus(beta, z(i))
            } else {
                v * sigmoid(beta, z(i))
            }
        });
        from_vec(out, shape)
    }

    fn fused_leading_row_sum(grad_y: FlexTensor, rows: usize) -> FlexTensor {
        let (shape, gs) = values(&grad_y);
        let width = row_width(&shape);
        let columns: Vec<f32> = (0..width)
            .into_par_iter()
            .map(|c| (0..rows).map(|r| f64::from(gs[r * width + c])).sum::<f64>() as f32)
            .collect();
        from_vec(columns, vec![width])
    }

    fn fused_softplus_tangent_backward(
        y: FlexTensor,
        bias: FlexTensor,
        grad: FlexTensor,
        rows: usize,
        beta: f32,
    ) -> FlexTensor {
        let (shape, ys) = values(&y);
        let (_, bs) = values(&bias);
        let (_, gs) = values(&grad);
        let width = row_width(&shape);
        let primal = rows * width;
        let blocks = ys.len().checked_div(primal).unwrap_or(0);
        let z = |i: usize| ys[i % primal] + bs[i % width];
        let out = map_indexed(&ys, |i, _| {
            let s = sigmoid(beta, z(i));
            if i >= primal {
                return gs[i] * s;
            }
            // d out_0 / d z = sigmoid; d (dz_k * sigmoid(beta z)) / d z = dz_k * beta * s (1 - s).
            let tangents: f32 = (1..blocks).map(|k| gs[i + k * primal] * ys[i + k * primal]).sum();
            gs[i] * s + tangents * beta * s * (1.0 - s)
        });
        from_vec(out, shape)
    }
}

#[derive(Debug)]
struct SoftplusBackward;

impl<B: FusedOps> Backward<B, 1> for SoftplusBackward {
    type State = (FloatTensor<B>, f32);
    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [parent] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, beta) = ops.state;
        if let Some(node) = parent {
            grads.register::<B>(node.id, B::fused_softplus_backward(x, grad, beta));
        }
    }
}

#[derive(Debug)]
struct SoftplusTangentBackward;

impl<B: FusedOps> Backward<B, 2> for SoftplusTangentBackward {
    type State = (FloatTensor<B>, FloatTensor<B>, usize, f32);
    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [y_parent, bias_parent] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (y, bias, rows, beta) = ops.state;
        let grad_y = B::fused_softplus_tangent_backward(y, bias, grad, rows, beta);
        if let Some(node) = bias_parent {
            grads.register::<B>(node.id, B::fused_leading_row_sum(grad_y.clone(), rows));
        }
        if let Some(node) = y_parent {
            grads.register::<B>(node.id, grad_y);
        }
    }
}

impl<B: FusedOps, C: CheckpointStrategy> FusedOps for Autodiff<B, C> {
    fn fused_softplus(x: FloatTensor<Self>, beta: f32) -> FloatTensor<Self> {
        match SoftplusBackward
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let saved = x.primitive().clone();
                let out = B::fused_softplus(x.into_primitive(), beta);
                prep.finish((saved, beta), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_softplus(x.into_primitive(), beta)),
        }
    }

    fn fused_softplus_backward(_: FloatTensor<Self>, _: FloatTensor<Self>, _: f32) -> FloatTensor<Self> {
        unreachable!("first-order only: the backward kernel runs on the inner backend")
    }

    fn fused_softplus_tangent(
        y: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        rows: usize,
        beta: f32,
    ) -> FloatTensor<Self> {
        match SoftplusTangentBackward
            .prepare::<C>([y.node(), bias.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let state = (y.primitive().clone(), bias.primitive().clone(), rows, beta);
                let out = B::fused_softplus_tangent(y.into_primitive(), bias.into_primitive(), rows, beta);
                prep.finish(state, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_softplus_tangent(
                y.into_primitive(),
                bias.into_primitive(),
                rows,
                beta,
            )),
        }
    }

    fn fused_leading_row_sum(_: FloatTensor<Self>, _: usize) -> FloatTensor<Self> {
        unreachable!("first-order only: the backward kernel runs on the inner backend")
    }

    fn fused_softplus_tangent_backward(
        _: FloatTensor<Self>,
        _: FloatTensor<Self>,
        _: FloatTensor<Self>,
        _: usize,
        _: f32,
    ) -> FloatTensor<Self> {
        unreachable!("first-order only: the backward kernel runs on the inner backend")
    }
}

/// Softplus with sharpness `beta`, fused.
pub fn softplus_fused<const D: usize>(x: Tensor<D>, beta: f32) -> Tensor<D> {
    Tensor::from_dispatch(Dispatch::fused_softplus(x.into_dispatch(), beta))
}

/// Bias and activation of a layer whose `x W` stacks `[primal; tangent_1; ...]` in blocks of `rows` rows.
pub fn softplus_tangent_fused(y: Tensor<2>, bias: Tensor<1>, rows: usize, beta: f32) -> Tensor<2> {
    Tensor::from_dispatch(Dispatch::fused_softplus_tangent(
        y.into_dispatch(),
        bias.into_dispatch(),
        rows,
        beta,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::activation;

    fn device() -> Device {
        Device::flex().autodiff()
    }

    fn values_of<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap_or_default()
    }

    #[test]
    fn softplus_matches_its_definition_in_f64_and_is_stable_at_extremes() {
        let xs = [-3.0f32, -0.05, -1e-3, 0.0, 2e-3, 0.04, 5.0, -80.0, 80.0];
        let t = Tensor::<1>::from_floats(xs, &device());
        let got = values_of(softplus_fused(t, 100.0));
        for (x, g) in xs.iter().zip(got) {
            let bx = 100.0 * *x as f64;
            let want = if bx > 30.0 {
                *x as f64
            } else {
                bx.exp().ln_1p() / 100.0
            };
            assert!((g as f64 - want).abs() < 1e-6, "x {x}: {g} vs {want}");
        }
    }

    #[test]
    fn softplus_backward_equals_the_builtin_autodiff() {
        let device = device();
        let data: Vec<f32> = (0..200).map(|i| (i as f32 - 100.0) * 7e-4).collect();
        let x = Tensor::<1>::from_floats(data.as_slice(), &device).require_grad();
        let w = Tensor::<1>::from_floats(
            data.iter().map(|v| 1.0 + v).collect::<Vec<_>>().as_slice(),
            &device,
        );
        let ours = (softplus_fused(x.clone(), 100.0) * w.clone()).sum().backward();
        let reference = (activation::softplus(x.clone(), 100.0) * w).sum().backward();
        let (a, b) = (
            values_of(x.grad(&ours).unwrap()),
            values_of(x.grad(&reference).unwrap()),
        );
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-5, "{p} vs {q}");
        }
    }

    /// The fused tangent op against the same expression built from builtin ops, forward and backward.
    #[test]
    fn softplus_tangent_equals_its_composition_from_builtin_ops() {
        let device = device();
        let (rows, width, blocks) = (5, 3, 4);
        let data: Vec<f32> = (0..rows * width * blocks)
            .map(|i| ((i * 37 % 23) as f32 - 11.0) * 3e-3)
            .collect();
        let y = Tensor::<1>::from_floats(data.as_slice(), &device)
            .reshape([rows * blocks, width])
            .require_grad();
        let bias = Tensor::<1>::from_floats([0.01, -0.02, 0.005], &device).require_grad();
        let weights: Vec<f32> = (0..data.len()).map(|i| ((i * 13 % 7) as f32) - 3.0).collect();
        let w = Tensor::<1>::from_floats(weights.as_slice(), &device).reshape([rows * blocks, width]);

        let fused = softplus_tangent_fused(y.clone(), bias.clone(), rows, 100.0);
        let z = y.clone().narrow(0, 0, rows) + bias.clone().unsqueeze::<2>();
        let s = activation::sigmoid(z.clone().mul_scalar(100.0));
        let tangents = y
            .clone()
            .narrow(0, rows, rows * (blocks - 1))
            .reshape([blocks - 1, rows, width])
            * s.unsqueeze::<3>();
        let composed = Tensor::cat(
            vec![
                activation::softplus(z, 100.0),
                tangents.reshape([rows * (blocks - 1), width]),
            ],
            0,
        );

        let (f, c) = (values_of(fused.clone()), values_of(composed.clone()));
        for (p, q) in f.iter().zip(&c) {
            assert!((p - q).abs() < 1e-6, "forward {p} vs {q}");
        }
        let fused_grads = (fused * w.clone()).sum().backward();
        let composed_grads = (composed * w).sum().backward();
        for param in [&y] {
            let a = values_of(param.grad(&fused_grads).unwrap());
            let b = values_of(param.grad(&composed_grads).unwrap());
            for (p, q) in a.iter().zip(&b) {
                assert!((p - q).abs() < 1e-4 * (1.0 + q.abs()), "backward y {p} vs {q}");
            }
        }
        let a = values_of(bias.grad(&fused_grads).unwrap());
        let b = values_of(bias.grad(&composed_grads).unwrap());
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-4 * (1.0 + q.abs()), "backward bias {p} vs {q}");
        }
    }
}
