use super::*;
use burn::tensor::activation;

fn device() -> Device {
    Device::flex().autodiff()
}

fn values_of<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap_or_default()
}

/// A deterministic spread of values in [-scale, scale].
fn spread(n: usize, salt: usize, scale: f32) -> Vec<f32> {
    (0..n)
        .map(|i| (((i * 7919 + salt * 104_729) % 2003) as f32 / 1001.0 - 1.0) * scale)
        .collect()
}

#[test]
fn exp_and_ln_1p_match_f64_over_their_ranges() {
    for k in 0..=40_000 {
        let t = -(k as f32) * 1e-3;
        let want = (t as f64).exp();
        let err = (exp_nonpositive(t) as f64 - want).abs() / want;
        assert!(err < 3e-7, "exp({t}): relative error {err}");
    }
    for k in 0..=10_000 {
        let e = if k == 0 { 0.0 } else { (k as f32 * 1e-4).powi(3) };
        let want = (e as f64).ln_1p();
        let err = (ln_1p_unit(e) as f64 - want).abs() / want.max(f64::MIN_POSITIVE);
        assert!(err < 3e-7 || want == 0.0, "ln_1p({e}): relative error {err}");
    }
    assert_eq!(ln_1p_unit(0.0), 0.0);
}

#[test]
fn softplus_and_sigmoid_match_their_definitions_in_f64_and_are_stable_at_extremes() {
    let mut xs: Vec<f32> = (-3000..=3000).map(|k| k as f32 * 1e-4).collect();
    xs.extend([-3.0, 5.0, -80.0, 80.0, 1e30, -1e30]);
    for x in xs {
        let bx = 100.0 * x as f64;
        let (sigmoid, softplus) = sigmoid_softplus(100.0, x);
        let want = if bx > 30.0 {
            x as f64
        } else {
            bx.exp().ln_1p() / 100.0
        };
        assert!(
            (softplus as f64 - want).abs() < 1e-6 * (1.0 + want.abs()),
            "softplus {x}: {softplus} vs {want}"
        );
        let want = 1.0 / (1.0 + (-bx).exp());
        assert!(
            (sigmoid as f64 - want).abs() < 1e-6,
            "sigmoid {x}: {sigmoid} vs {want}"
        );
    }
}

/// The network built from burn's builtin ops: matmul, softplus and sigmoid, tangents as extra row blocks.
fn builtin(
    x: Tensor<2>,
    layers: &[(Tensor<2>, Tensor<1>)],
    points: usize,
    blocks: usize,
    beta: f32,
) -> Tensor<2> {
    let mut h = x;
    let (last, hidden) = layers.split_last().unwrap();
    for (w, b) in hidden {
        let y = h.matmul(w.clone());
        let width = y.dims()[1];
        let z = y.clone().narrow(0, 0, points) + b.clone().unsqueeze::<2>();
        let s = activation::sigmoid(z.clone().mul_scalar(beta));
        let mut parts = vec![activation::softplus(z, beta as f64)];
        if blocks > 1 {
            let t = y
                .narrow(0, points, points * (blocks - 1))
                .reshape([blocks - 1, points, width])
                * s.unsqueeze::<3>();
            parts.push(t.reshape([points * (blocks - 1), width]));
        }
        h = Tensor::cat(parts, 0);
    }
    let y = h.matmul(last.0.clone());
    let bias = Tensor::cat(
        vec![
            last.1.clone().unsqueeze::<2>().repeat_dim(0, points),
            Tensor::zeros([points * (blocks - 1), 1], &y.device()),
        ],
        0,
    );
    y + bias
}

fn random_layers(shape: &MlpShape, device: &Device) -> Vec<(Tensor<2>, Tensor<1>)> {
    (0..=shape.hidden)
        .map(|l| {
            let (i, o) = shape.dims(l);
            let w = Tensor::<1>::from_floats(spread(i * o, l, 0.4).as_slice(), device)
                .reshape([i, o])
                .require_grad();
            let b = Tensor::<1>::from_floats(spread(o, l + 10, 0.05).as_slice(), device).require_grad();
            (w, b)
        })
        .collect()
}

fn flat(layers: &[(Tensor<2>, Tensor<1>)]) -> Tensor<1> {
    let parts = layers
        .iter()
        .flat_map(|(w, b)| {
            let n = w.dims()[0] * w.dims()[1];
            [w.clone().reshape([n]), b.clone()]
        })
        .collect();
    Tensor::cat(parts, 0)
}

/// Forward values and every parameter's gradient against burn's own autodiff of the builtin network, on
/// more points than one chunk holds and with and without tangent blocks.
#[test]
fn fused_network_equals_the_builtin_network_forward_and_backward() {
    let device = device();
    let shape = MlpShape::new(7, 24, 3);
    for (points, blocks) in [(CHUNK_POINTS + 37, 4), (2 * CHUNK_POINTS + 5, 1), (9, 4)] {
        let layers = random_layers(&shape, &device);
        let x = Tensor::<1>::from_floats(spread(points * blocks * shape.inputs, 3, 1.0).as_slice(), &device)
            .reshape([points * blocks, shape.inputs]);
        let weights = Tensor::<1>::from_floats(spread(points * blocks, 5, 1.0).as_slice(), &device)
            .reshape([points * blocks, 1]);
        let fused = mlp_fused(x.clone(), flat(&layers), shape, points, 100.0);
        let reference = builtin(x, &layers, points, blocks, 100.0);
        for (p, q) in values_of(fused.clone()).iter().zip(values_of(reference.clone())) {
            assert!(
                (p - q).abs() < 1e-5 * (1.0 + q.abs()),
                "forward {p} vs {q} ({points} x {blocks})"
            );
        }
        let fused_grads = (fused * weights.clone()).sum().backward();
        let reference_grads = (reference * weights).sum().backward();
        for (l, (w, b)) in layers.iter().enumerate() {
            for (name, a, r) in [
                (
                    "weight",
                    values_of(w.grad(&fused_grads).unwrap()),
                    values_of(w.grad(&reference_grads).unwrap()),
                ),
                (
                    "bias",
                    values_of(b.grad(&fused_grads).unwrap()),
                    values_of(b.grad(&reference_grads).unwrap()),
                ),
            ] {
                let scale = r.iter().fold(1e-3f32, |m, v| m.max(v.abs()));
                for (p, q) in a.iter().zip(&r) {
                    assert!(
                        (p - q).abs() < 2e-4 * scale,
                        "layer {l} {name}: {p} vs {q} ({points} x {blocks})"
                    );
                }
            }
        }
    }
}

/// The gradient is summed over chunks in chunk order: one thread and two give the same bits.
#[test]
fn gradients_do_not_depend_on_the_thread_count() {
    let shape = MlpShape::new(5, 16, 2);
    let points = 3 * CHUNK_POINTS + 11;
    let params = spread(shape.parameters(), 1, 0.5);
    let x = spread(points * 4 * shape.inputs, 2, 1.0);
    let g = spread(points * 4, 3, 1.0);
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let (out, tape) = forward(&shape, &params, &x, points, 100.0, true);
            (out, backward(&shape, &params, &tape, &g, points, 100.0))
        })
    };
    assert_eq!(run(1), run(2));
}
