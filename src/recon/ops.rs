//! The SDF network's whole stack of softplus layers, carrying forward-mode tangents, as one burn op with a
//! hand-written backward pass: rows in chunks on the job's pool, each chunk's matrices by `gemm` in place.
//!
//! Built from burn's own ops, a training step spent most of its time outside the matrix products: a fresh
//! buffer per op, the autodiff graph's bookkeeping, copies between ops, and element-wise passes that Flex
//! runs on one thread below four million elements (rust-ml-stack sections 3 and 4). Here one chunk of
//! points goes through every layer while it is in cache, and the weight gradients are summed over chunks
//! in chunk order, so the result does not depend on the number of threads.

use std::ops::Range;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Dispatch, Flex, backend_extension, tensor::FloatTensor};
use burn::prelude::*;
use burn::tensor::TensorData;
use rayon::prelude::*;

/// Points per chunk: a chunk's rows (up to four blocks of them) and its layer buffers stay in L2, and
/// three thousand points still split into a dozen tasks for the pool.
const CHUNK_POINTS: usize = 256;
/// `exp` arguments below this are clamped: exp(-40) is already far below f32 resolution next to 1, and
/// smaller values turn denormal, which costs about a hundred cycles per element on x86.
const EXP_FLOOR: f32 = -40.0;

/// Sizes of a softplus network with one output: `inputs -> width (hidden times) -> 1`. Its parameters
/// lie flat, layer by layer: the weight `[inputs, outputs]` row-major, then the bias.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MlpShape {
    pub inputs: usize,
    pub width: usize,
    pub hidden: usize,
}

impl MlpShape {
    pub const fn new(inputs: usize, width: usize, hidden: usize) -> Self {
        Self {
            inputs,
            width,
            hidden,
        }
    }

    /// Inputs and outputs of layer `l`; layer `hidden` is the output layer.
    pub fn dims(&self, l: usize) -> (usize, usize) {
        let inputs = if l == 0 { self.inputs } else { self.width };
        let outputs = if l == self.hidden { 1 } else { self.width };
        (inputs, outputs)
    }

    /// Where layer `l`'s weight starts in the flat parameters; its bias follows it.
    fn offset(&self, l: usize) -> usize {
        (0..l)
            .map(|k| {
                let (i, o) = self.dims(k);
                i * o + o
            })
            .sum()
    }

    pub fn parameters(&self) -> usize {
        self.offset(self.hidden + 1)
    }

    /// Layer `l`'s weight and bias in `params`.
    fn layer<'a>(&self, params: &'a [f32], l: usize) -> (&'a [f32], &'a [f32]) {
        let (i, o) = self.dims(l);
        let start = self.offset(l);
        (
            &params[start..start + i * o],
            &params[start + i * o..start + i * o + o],
        )
    }

    /// Floats the tape keeps per row: the input, then per hidden layer its activation record and output.
    fn tape_per_row(&self) -> usize {
        self.inputs + 2 * self.hidden * self.width
    }
}

/// `e^t` for `t <= 0` (clamped at `EXP_FLOOR`): `2^n e^r` with `|r| <= ln 2 / 2` and a degree-7 Taylor
/// polynomial, relative error under 1e-7. Branch-free, unlike libm's `expf`, so loops over it vectorize.
#[inline(always)]
fn exp_nonpositive(t: f32) -> f32 {
    // Adding and removing 1.5 * 2^23 rounds to the nearest integer without a rounding instruction.
    const ROUND: f32 = 12_582_912.0;
    let t = t.max(EXP_FLOOR);
    let n = (t * std::f32::consts::LOG2_E + ROUND) - ROUND;
    // ln 2 in two parts (Cody and Waite): the first has few bits, so n times it is exact.
    let r = (t - n * (355.0 / 512.0)) + n * 2.121_944_4e-4;
    let mut p = 1.0 / 5040.0;
    for c in [1.0 / 720.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = p * r + c;
    }
    // n >= -58 here, so the biased exponent stays normal.
    p * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// `ln(1 + e)` for `e` in `[0, 1]`: `2 atanh(s)` with `s = e / (2 + e) <= 1/3`, odd powers to `s^13`
/// (error under 1e-8), so small `e` keep their relative precision.
#[inline(always)]
fn ln_1p_unit(e: f32) -> f32 {
    let s = e / (2.0 + e);
    let s2 = s * s;
    let mut p = 1.0 / 13.0;
    for c in [1.0 / 11.0, 1.0 / 9.0, 1.0 / 7.0, 1.0 / 5.0, 1.0 / 3.0, 1.0] {
        p = p * s2 + c;
    }
    2.0 * s * p
}

/// `sigmoid(beta x)` and `softplus_beta(x) = ln(1 + e^{beta x}) / beta` from one exponential:
/// with `e = e^{-|beta x|}`, softplus is `max(x, 0) + ln(1 + e) / beta`, which never overflows.
#[inline(always)]
fn sigmoid_softplus(beta: f32, x: f32) -> (f32, f32) {
    let bx = beta * x;
    let e = exp_nonpositive(-bx.abs());
    let inverse = 1.0 / (1.0 + e);
    let sigmoid = if bx >= 0.0 { inverse } else { e * inverse };
    (sigmoid, x.max(0.0) + ln_1p_unit(e) / beta)
}

/// A matrix inside a slice, by its row and column strides.
#[derive(Clone, Copy)]
struct View<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

impl<'a> View<'a> {
    fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            row_stride: cols,
            col_stride: 1,
        }
    }

    fn transposed(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
            ..self
        }
    }

    /// Whether every element the strides reach lies inside the slice.
    fn fits(&self) -> bool {
        self.rows == 0
            || self.cols == 0
            || (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride < self.data.len()
    }
}

/// `dst = lhs rhs` (or `dst += lhs rhs` with `accumulate`), `dst` row-major, on the calling thread.
fn matmul(dst: &mut [f32], lhs: View, rhs: View, accumulate: bool) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    assert!(
        rhs.rows == k && lhs.fits() && rhs.fits() && dst.len() >= m * n,
        "matmul sizes"
    );
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst[..m * n].fill(0.0);
        }
        return;
    }
    // SAFETY: the assertion above keeps every element gemm reads inside `lhs` and `rhs` and every element
    // it writes inside `dst`, and `dst` is borrowed mutably, so it aliases neither operand.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.data.as_ptr(),
            lhs.col_stride as isize,
            lhs.row_stride as isize,
            rhs.data.as_ptr(),
            rhs.col_stride as isize,
            rhs.row_stride as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// The chunks of `points` points, in order.
fn chunks(points: usize) -> impl Iterator<Item = Range<usize>> {
    (0..points.div_ceil(CHUNK_POINTS)).map(move |c| c * CHUNK_POINTS..((c + 1) * CHUNK_POINTS).min(points))
}

/// Copies the chunk's rows of every block (`blocks` blocks of `points` rows of `width`) into `dst`,
/// block after block.
fn gather(src: &[f32], points: usize, blocks: usize, width: usize, range: &Range<usize>, dst: &mut [f32]) {
    let m = range.len();
    for b in 0..blocks {
        let from = (b * points + range.start) * width;
        dst[b * m * width..(b + 1) * m * width].copy_from_slice(&src[from..from + m * width]);
    }
}

/// One chunk of `m` points, rows `blocks * m` block after block (primal first), through every layer.
/// `tape` starts with the chunk's input and receives, per hidden layer, the activation record (primal
/// rows: `sigmoid(beta z)`; tangent rows: the pre-activation tangent `dz`) and the layer's output.
/// Writes the network's `blocks * m` outputs to `out`; the output bias joins the primal rows only.
fn forward_chunk(
    shape: &MlpShape,
    params: &[f32],
    beta: f32,
    m: usize,
    blocks: usize,
    tape: &mut [f32],
    out: &mut [f32],
) {
    let (rows, width) = (blocks * m, shape.width);
    let mut start = 0;
    for l in 0..shape.hidden {
        let (inputs, _) = shape.dims(l);
        let (weight, bias) = shape.layer(params, l);
        let (done, rest) = tape.split_at_mut(start + rows * inputs);
        let (record, rest) = rest.split_at_mut(rows * width);
        let output = &mut rest[..rows * width];
        let x = View::row_major(&done[start..], rows, inputs);
        matmul(record, x, View::row_major(weight, inputs, width), false);
        activate(record, output, bias, m, width, beta);
        start += rows * (inputs + width);
    }
    let (weight, bias) = shape.layer(params, shape.hidden);
    let last = View::row_major(&tape[start..start + rows * width], rows, width);
    matmul(out, last, View::row_major(weight, width, 1), false);
    out[..m].iter_mut().for_each(|v| *v += bias[0]);
}

/// Bias and softplus on the primal rows, `dz * sigmoid(beta z)` on the tangent rows; `record` keeps the
/// primal rows' sigmoid in place of `z`. Runs with the CPU's widest vectors (pulp picks them at run time).
fn activate(record: &mut [f32], output: &mut [f32], bias: &[f32], m: usize, width: usize, beta: f32) {
    struct Op<'a>(&'a mut [f32], &'a mut [f32], &'a [f32], usize, usize, f32);
    impl pulp::WithSimd for Op<'_> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, _: S) {
            let Op(record, output, bias, m, width, beta) = self;
            let (primal, tangent_records) = record.split_at_mut(m * width);
            let (primal_out, tangent_out) = output.split_at_mut(m * width);
            for (z, out) in primal
                .chunks_exact_mut(width)
                .zip(primal_out.chunks_exact_mut(width))
            {
                for ((z, out), b) in z.iter_mut().zip(out).zip(bias) {
                    (*z, *out) = sigmoid_softplus(beta, *z + b);
                }
            }
            let rows = tangent_records
                .chunks_exact(width)
                .zip(tangent_out.chunks_exact_mut(width));
            for (t, (dz, out)) in rows.enumerate() {
                let s = &primal[(t % m) * width..(t % m + 1) * width];
                out.iter_mut().zip(dz).zip(s).for_each(|((o, d), s)| *o = d * s);
            }
        }
    }
    pulp::Arch::new().dispatch(Op(record, output, bias, m, width, beta));
}

/// The parameters' gradient from one chunk's tape and the gradient of its outputs, added to `grads`.
/// `dx` and `dz` are scratch of `blocks * m * width` each.
#[allow(clippy::too_many_arguments)]
fn backward_chunk(
    shape: &MlpShape,
    params: &[f32],
    beta: f32,
    m: usize,
    blocks: usize,
    tape: &[f32],
    grad_out: &[f32],
    grads: &mut [f32],
    (dx, dz): (&mut Vec<f32>, &mut Vec<f32>),
) {
    let (rows, width) = (blocks * m, shape.width);
    let starts: Vec<usize> = (0..=shape.hidden)
        .scan(0, |s, l| {
            let at = *s;
            *s += rows * (shape.dims(l).0 + width);
            Some(at)
        })
        .collect();
    // The output layer: one column.
    let (out_weight, _) = shape.layer(params, shape.hidden);
    let last = &tape[starts[shape.hidden]..starts[shape.hidden] + rows * width];
    let at = shape.offset(shape.hidden);
    matmul(
        &mut grads[at..at + width],
        View::row_major(last, rows, width).transposed(),
        View::row_major(grad_out, rows, 1),
        true,
    );
    grads[at + width] += grad_out[..m].iter().sum::<f32>();
    dx.resize(rows * width, 0.0);
    dz.resize(rows * width, 0.0);
    matmul(
        dx,
        View::row_major(grad_out, rows, 1),
        View::row_major(out_weight, 1, width),
        false,
    );
    for l in (0..shape.hidden).rev() {
        let (inputs, _) = shape.dims(l);
        let x = &tape[starts[l]..starts[l] + rows * inputs];
        let record = &tape[starts[l] + rows * inputs..starts[l] + rows * (inputs + width)];
        deactivate(record, dx, dz, m, width, beta);
        let at = shape.offset(l);
        let bias_grad = &mut grads[at + inputs * width..at + inputs * width + width];
        for i in 0..m {
            bias_grad
                .iter_mut()
                .zip(&dz[i * width..(i + 1) * width])
                .for_each(|(g, d)| *g += d);
        }
        matmul(
            &mut grads[at..at + inputs * width],
            View::row_major(x, rows, inputs).transposed(),
            View::row_major(dz, rows, width),
            true,
        );
        if l > 0 {
            let (weight, _) = shape.layer(params, l);
            matmul(
                dx,
                View::row_major(dz, rows, width),
                View::row_major(weight, inputs, width).transposed(),
                false,
            );
        }
    }
}

/// The gradient at a layer's pre-activation from the gradient at its output: tangent rows `dx * s`,
/// primal rows `dx * s + sum_k dx_k dz_k * beta s (1 - s)`, `s` the primal rows' sigmoid.
fn deactivate(record: &[f32], dx: &[f32], dz: &mut [f32], m: usize, width: usize, beta: f32) {
    struct Op<'a>(&'a [f32], &'a [f32], &'a mut [f32], usize, usize, f32);
    impl pulp::WithSimd for Op<'_> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, _: S) {
            let Op(record, dx, dz, m, width, beta) = self;
            let (sigmoids, tangent_records) = record.split_at(m * width);
            let (dx_primal, dx_tangent) = dx.split_at(m * width);
            let (dz_primal, dz_tangent) = dz.split_at_mut(m * width);
            // dz_primal first gathers the tangents' sum, block after block.
            dz_primal.fill(0.0);
            let rows = dz_tangent
                .chunks_exact_mut(width)
                .zip(dx_tangent.chunks_exact(width));
            for (t, ((dz, dx), tangent)) in rows.zip(tangent_records.chunks_exact(width)).enumerate() {
                let i = t % m;
                let s = &sigmoids[i * width..(i + 1) * width];
                let sum = &mut dz_primal[i * width..(i + 1) * width];
                for (((dz, dx), tangent), (s, sum)) in
                    dz.iter_mut().zip(dx).zip(tangent).zip(s.iter().zip(sum))
                {
                    *dz = dx * s;
                    *sum += dx * tangent;
                }
            }
            for ((dz, dx), s) in dz_primal.iter_mut().zip(dx_primal).zip(sigmoids) {
                *dz = dx * s + *dz * beta * s * (1.0 - s);
            }
        }
    }
    pulp::Arch::new().dispatch(Op(record, dx, dz, m, width, beta));
}

/// Tapes whose backward pass has run, kept for the next forward pass: a tape is tens of megabytes, which
/// the allocator maps fresh from the kernel every time, and faulting its pages in cost a sixth of a step.
/// Shared by every job in the process, so at most `KEPT_TAPES` wait here.
static SPENT_TAPES: std::sync::Mutex<Vec<Vec<f32>>> = std::sync::Mutex::new(Vec::new());
const KEPT_TAPES: usize = 2;

/// A tape of `len` floats, reusing a spent one when there is one; the forward pass writes every float.
fn recycled_tape(len: usize) -> Vec<f32> {
    let spent = SPENT_TAPES.lock().ok().and_then(|mut kept| kept.pop());
    let mut tape = spent.unwrap_or_default();
    tape.resize(len, 0.0);
    tape
}

fn recycle_tape(tape: Vec<f32>) {
    if let Ok(mut kept) = SPENT_TAPES.lock()
        && kept.len() < KEPT_TAPES
    {
        kept.push(tape);
    }
}

/// The network on `points` points whose encoded rows `x` come in `blocks` blocks; with `keep_tape` also
/// the tape the backward pass reads (chunk after chunk).
fn forward(
    shape: &MlpShape,
    params: &[f32],
    x: &[f32],
    points: usize,
    beta: f32,
    keep_tape: bool,
) -> (Vec<f32>, Vec<f32>) {
    let blocks = (x.len() / shape.inputs).checked_div(points).unwrap_or(0);
    let per_row = shape.tape_per_row();
    let ranges: Vec<Range<usize>> = chunks(points).collect();
    let mut tape = if keep_tape {
        recycled_tape(points * blocks * per_row)
    } else {
        Vec::new()
    };
    let mut regions: Vec<Option<&mut [f32]>> = Vec::with_capacity(ranges.len());
    let mut rest = tape.as_mut_slice();
    for range in &ranges {
        if keep_tape {
            let (region, tail) = rest.split_at_mut(range.len() * blocks * per_row);
            regions.push(Some(region));
            rest = tail;
        } else {
            regions.push(None);
        }
    }
    let outputs: Vec<Vec<f32>> = ranges
        .par_iter()
        .zip(regions.into_par_iter())
        .map(|(range, region)| {
            let rows = range.len() * blocks;
            let mut own = Vec::new();
            let tape = match region {
                Some(region) => region,
                None => {
                    own.resize(rows * per_row, 0.0);
                    own.as_mut_slice()
                }
            };
            gather(x, points, blocks, shape.inputs, range, tape);
            let mut out = vec![0f32; rows];
            forward_chunk(shape, params, beta, range.len(), blocks, tape, &mut out);
            out
        })
        .collect();
    let mut out = vec![0f32; points * blocks];
    for (range, chunk) in ranges.iter().zip(&outputs) {
        for b in 0..blocks {
            let m = range.len();
            out[b * points + range.start..b * points + range.end].copy_from_slice(&chunk[b * m..(b + 1) * m]);
        }
    }
    (out, tape)
}

/// The parameters' gradient from the tape of `forward` and the gradient of its outputs.
fn backward(
    shape: &MlpShape,
    params: &[f32],
    tape: &[f32],
    grad_out: &[f32],
    points: usize,
    beta: f32,
) -> Vec<f32> {
    let blocks = grad_out.len().checked_div(points).unwrap_or(0);
    let per_row = shape.tape_per_row();
    let ranges: Vec<Range<usize>> = chunks(points).collect();
    let per_chunk: Vec<Vec<f32>> = ranges
        .par_iter()
        .map_init(
            || (Vec::new(), Vec::new(), Vec::new()),
            |(g, dx, dz), range| {
                let m = range.len();
                let start = range.start * blocks * per_row;
                let tape = &tape[start..start + m * blocks * per_row];
                g.resize(m * blocks, 0.0);
                gather(grad_out, points, blocks, 1, range, g);
                let mut grads = vec![0f32; shape.parameters()];
                backward_chunk(shape, params, beta, m, blocks, tape, g, &mut grads, (dx, dz));
                grads
            },
        )
        .collect();
    // Summed in chunk order, so one thread and two give the same bits.
    let mut total = vec![0f32; shape.parameters()];
    total.par_chunks_mut(4096).enumerate().for_each(|(c, dst)| {
        for chunk in &per_chunk {
            dst.iter_mut().zip(&chunk[c * 4096..]).for_each(|(t, g)| *t += g);
        }
    });
    total
}

fn contiguous_values(x: &FlexTensor) -> std::borrow::Cow<'_, [f32]> {
    match x.as_slice::<f32>() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => {
            let c = x.to_contiguous();
            std::borrow::Cow::Owned(c.as_slice::<f32>().map(<[f32]>::to_vec).unwrap_or_default())
        }
    }
}

fn from_vec(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

/// `forward` on Flex tensors: the outputs `[rows, 1]` and the tape.
fn forward_flex(
    x: &FlexTensor,
    params: &FlexTensor,
    shape: MlpShape,
    points: usize,
    beta: f32,
    keep_tape: bool,
) -> (FlexTensor, Vec<f32>) {
    let (out, tape) = forward(
        &shape,
        &contiguous_values(params),
        &contiguous_values(x),
        points,
        beta,
        keep_tape,
    );
    let rows = out.len();
    (from_vec(out, vec![rows, 1]), tape)
}

#[backend_extension(Autodiff, Flex)]
pub trait FusedOps: burn::backend::Backend {
    /// The network `[inputs, width, hidden]` with flat `params` on encoded rows `x` (`[blocks * points,
    /// inputs]`: the primal rows, then any tangent rows); out `[blocks * points, 1]`. `x` is data: no
    /// gradient flows to it.
    fn fused_mlp(
        x: FloatTensor<Self>,
        params: FloatTensor<Self>,
        inputs: usize,
        width: usize,
        hidden: usize,
        points: usize,
        beta: f32,
    ) -> FloatTensor<Self>;
    /// `fused_mlp` and the tape its backward pass reads.
    fn fused_mlp_taped(
        x: FloatTensor<Self>,
        params: FloatTensor<Self>,
        inputs: usize,
        width: usize,
        hidden: usize,
        points: usize,
        beta: f32,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);
    /// The gradient of the flat parameters from the tape and the gradient of the outputs.
    #[allow(clippy::too_many_arguments)]
    fn fused_mlp_backward(
        tape: FloatTensor<Self>,
        params: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        inputs: usize,
        width: usize,
        hidden: usize,
        points: usize,
        beta: f32,
    ) -> FloatTensor<Self>;
}

impl FusedOps for Flex {
    fn fused_mlp(
        x: FlexTensor,
        params: FlexTensor,
        inputs: usize,
        width: usize,
        hidden: usize,
        points: usize,
        beta: f32,
    ) -> FlexTensor {
        forward_flex(
            &x,
            &params,
            MlpShape::new(inputs, width, hidden),
            points,
            beta,
            false,
        )
        .0
    }

    fn fused_mlp_taped(
        x: FlexTensor,
        params: FlexTensor,
        inputs: usize,
        width: usize,
        hidden: usize,
        points: usize,
        beta: f32,
    ) -> (FlexTensor, FlexTensor) {
        let (out, tape) = forward_flex(
            &x,
            &params,
            MlpShape::new(inputs, width, hidden),
            points,
            beta,
            true,
        );
        let taped = tape.len();
        (out, from_vec(tape, vec![taped]))
    }

    fn fused_mlp_backward(
        tape: FlexTensor,
        params: FlexTensor,
        grad: FlexTensor,
        inputs: usize,
        width: usize,
        hidden: usize,
        points: usize,
        beta: f32,
    ) -> FlexTensor {
        let shape = MlpShape::new(inputs, width, hidden);
        let grads = backward(
            &shape,
            &contiguous_values(&params),
            &contiguous_values(&tape),
            &contiguous_values(&grad),
            points,
            beta,
        );
        if let Ok(spent) = tape.into_data().try_into_vec::<f32>() {
            recycle_tape(spent);
        }
        let n = grads.len();
        from_vec(grads, vec![n])
    }
}

#[derive(Debug)]
struct MlpBackward;

impl<B: FusedOps> Backward<B, 1> for MlpBackward {
    type State = (FloatTensor<B>, FloatTensor<B>, MlpShape, usize, f32);
    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [parent] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (tape, params, shape, points, beta) = ops.state;
        if let Some(node) = parent {
            let g = B::fused_mlp_backward(
                tape,
                params,
                grad,
                shape.inputs,
                shape.width,
                shape.hidden,
                points,
                beta,
            );
            grads.register::<B>(node.id, g);
        }
    }
}

impl<B: FusedOps, C: CheckpointStrategy> FusedOps for Autodiff<B, C> {
    fn fused_mlp(
        x: FloatTensor<Self>,
        params: FloatTensor<Self>,
        inputs: usize,
        width: usize,
        hidden: usize,
        points: usize,
        beta: f32,
    ) -> FloatTensor<Self> {
        let x = x.into_primitive();
        match MlpBackward
            .prepare::<C>([params.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let saved = params.primitive().clone();
                let (out, tape) =
                    B::fused_mlp_taped(x, params.into_primitive(), inputs, width, hidden, points, beta);
                let shape = MlpShape::new(inputs, width, hidden);
                prep.finish((tape, saved, shape, points, beta), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_mlp(
                x,
                params.into_primitive(),
                inputs,
                width,
                hidden,
                points,
                beta,
            )),
        }
    }

    fn fused_mlp_taped(
        _: FloatTensor<Self>,
        _: FloatTensor<Self>,
        _: usize,
        _: usize,
        _: usize,
        _: usize,
        _: f32,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        unreachable!("the tape is the inner backend's: fused_mlp keeps it")
    }

    fn fused_mlp_backward(
        _: FloatTensor<Self>,
        _: FloatTensor<Self>,
        _: FloatTensor<Self>,
        _: usize,
        _: usize,
        _: usize,
        _: usize,
        _: f32,
    ) -> FloatTensor<Self> {
        unreachable!("first-order only: the backward kernel runs on the inner backend")
    }
}

/// The softplus network `shape` with sharpness `beta` on encoded rows `x` (`[blocks * points, inputs]`),
/// its flat parameters tracked: `[blocks * points, 1]`, the output bias on the first block only.
pub fn mlp_fused(x: Tensor<2>, params: Tensor<1>, shape: MlpShape, points: usize, beta: f32) -> Tensor<2> {
    Tensor::from_dispatch(Dispatch::fused_mlp(
        x.into_dispatch(),
        params.into_dispatch(),
        shape.inputs,
        shape.width,
        shape.hidden,
        points,
        beta,
    ))
}

#[cfg(test)]
mod tests;
