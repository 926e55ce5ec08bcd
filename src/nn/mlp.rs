//! Multilayer perceptron: dense layers `z = x W + b` with ReLU between them and a chosen output
//! activation, batched forward with a reusable cache, backward to parameter and input gradients.
//!
//! Layout: a batch is a row-major `batch x features` matrix; `W` is `inputs x outputs`, so a
//! layer is one matrix multiply ([`super::gemm`]: AVX-512 or AVX2 kernels with the bias and ReLU
//! fused into the store, `matrixmultiply` elsewhere; single-threaded, hence deterministic). Backward per
//! layer, with `dA` the gradient of the loss with respect to the layer's output after its
//! activation: `dZ = dA * act'(A)`, `dW = X^T dZ`, `db = sum_rows dZ`, `dX = dZ W^T` (the ReLU
//! derivative of the layer below fused into the store of `dX`).

use ndarray::{Array1, Array2, ArrayView2};

use super::gemm::{gemm, Epilogue};
use rand_core::Rng;

/// Activation after a layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Identity,
    Relu,
    Tanh,
}

impl Activation {
    #[inline]
    fn apply(self, z: f32) -> f32 {
        match self {
            Activation::Identity => z,
            Activation::Relu => z.max(0.0),
            Activation::Tanh => z.tanh(),
        }
    }

    /// Derivative expressed through the activation's output `y`.
    #[inline]
    fn derivative_from_output(self, y: f32) -> f32 {
        match self {
            Activation::Identity => 1.0,
            Activation::Relu => {
                if y > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            Activation::Tanh => 1.0 - y * y,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Activation::Identity => "identity",
            Activation::Relu => "relu",
            Activation::Tanh => "tanh",
        }
    }
}

/// The shape of a network: input width, hidden widths (ReLU after each), output width and the
/// output activation. The paper's nets are `hidden = [256; 4]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MlpSpec {
    pub input: usize,
    pub hidden: Vec<usize>,
    pub output: usize,
    pub output_activation: Activation,
}

impl MlpSpec {
    /// Widths of every layer boundary: input, hidden..., output.
    pub fn widths(&self) -> Vec<usize> {
        let mut w = vec![self.input];
        w.extend(&self.hidden);
        w.push(self.output);
        w
    }

    /// Multiply-adds of one forward pass for one sample.
    pub fn macs_per_sample(&self) -> usize {
        self.widths().windows(2).map(|p| p[0] * p[1]).sum()
    }
}

/// One fully connected layer: `W` is `inputs x outputs`, `b` has `outputs` entries.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    pub w: Array2<f32>,
    pub b: Array1<f32>,
}

impl Dense {
    pub fn zeros(inputs: usize, outputs: usize) -> Dense {
        Dense {
            w: Array2::zeros((inputs, outputs)),
            b: Array1::zeros(outputs),
        }
    }

    /// PyTorch's `nn.Linear` default: W and b uniform in +-1/sqrt(inputs).
    pub fn init(inputs: usize, outputs: usize, rng: &mut impl Rng) -> Dense {
        let bound = 1.0 / (inputs as f32).sqrt();
        let mut d = Dense::zeros(inputs, outputs);
        for x in d.w.iter_mut().chain(d.b.iter_mut()) {
            *x = (2.0 * uniform01(rng) - 1.0) * bound;
        }
        d
    }
}

/// Uniform in [0, 1) with 24 random bits (exact in f32).
pub fn uniform01(rng: &mut impl Rng) -> f32 {
    (rng.next_u32() >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// A multilayer perceptron.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    spec: MlpSpec,
    pub layers: Vec<Dense>,
}

/// Gradients with the shapes of an [`Mlp`]'s parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct MlpGrads {
    pub layers: Vec<Dense>,
}

impl MlpGrads {
    /// Parameter tensors as flat slices, in the order of [`Mlp::params_mut`].
    pub fn tensors(&self) -> impl Iterator<Item = &[f32]> {
        self.layers.iter().flat_map(|d| {
            [
                d.w.as_slice().expect("standard layout"),
                d.b.as_slice().expect("standard layout"),
            ]
        })
    }
}

/// Activations (and scratch for gradients) of one batched forward pass, reused between calls so
/// that an update allocates nothing once warm.
#[derive(Debug, Clone, Default)]
pub struct MlpCache {
    /// `acts[0]` is the input, `acts[i + 1]` the output of layer `i` after its activation.
    acts: Vec<Array2<f32>>,
    /// `delta[i]`: gradient of the loss with respect to `acts[i]` (for hidden layers, after
    /// backward, with respect to the layer's value before its ReLU); empty until a backward.
    delta: Vec<Array2<f32>>,
}

impl MlpCache {
    pub fn new() -> MlpCache {
        MlpCache::default()
    }

    /// Shapes the activations for `batch` rows, reusing the buffers' memory: a searching tree
    /// calls the actor with a different batch per level, and forward-only callers never need the
    /// gradient buffers (those are shaped by [`Mlp::backward`]).
    fn shape_for(&mut self, spec: &MlpSpec, batch: usize) {
        let widths = spec.widths();
        self.acts
            .resize_with(widths.len(), || Array2::zeros((0, 0)));
        for (a, &w) in self.acts.iter_mut().zip(&widths) {
            reshape(a, batch, w);
        }
    }

    /// Shapes the gradient buffers like the activations.
    fn shape_deltas(&mut self) {
        self.delta
            .resize_with(self.acts.len(), || Array2::zeros((0, 0)));
        for (d, a) in self.delta.iter_mut().zip(&self.acts) {
            reshape(d, a.nrows(), a.ncols());
        }
    }

    /// The input buffer (`batch x input`), for callers that assemble inputs in place (a critic's
    /// `[s, a]`); follow with [`Mlp::forward_prepared`].
    pub fn input_mut(&mut self, spec: &MlpSpec, batch: usize) -> &mut Array2<f32> {
        self.shape_for(spec, batch);
        &mut self.acts[0]
    }

    /// The network output of the last forward pass (`batch x output`).
    pub fn output(&self) -> ArrayView2<'_, f32> {
        self.acts.last().expect("forward ran").view()
    }

    /// The input of the last forward pass.
    pub fn input(&self) -> ArrayView2<'_, f32> {
        self.acts[0].view()
    }

    /// Gradient with respect to the input from the last `backward(.., want_input_grad = true)`.
    pub fn input_grad(&self) -> ArrayView2<'_, f32> {
        self.delta[0].view()
    }
}

impl Mlp {
    /// A network with PyTorch's default initialisation drawn from `rng`.
    pub fn new(spec: MlpSpec, rng: &mut impl Rng) -> Mlp {
        let layers = spec
            .widths()
            .windows(2)
            .map(|p| Dense::init(p[0], p[1], rng))
            .collect();
        Mlp { spec, layers }
    }

    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    pub fn n_params(&self) -> usize {
        self.layers.iter().map(|d| d.w.len() + d.b.len()).sum()
    }

    /// Zero gradients of this network's shape.
    pub fn zero_grads(&self) -> MlpGrads {
        MlpGrads {
            layers: self
                .layers
                .iter()
                .map(|d| Dense::zeros(d.w.nrows(), d.w.ncols()))
                .collect(),
        }
    }

    /// Parameter tensors (W then b, layer by layer) as flat slices.
    pub fn tensors(&self) -> impl Iterator<Item = &[f32]> {
        self.layers.iter().flat_map(|d| {
            [
                d.w.as_slice().expect("standard layout"),
                d.b.as_slice().expect("standard layout"),
            ]
        })
    }

    /// Mutable parameter tensors in the order of [`Mlp::tensors`].
    pub fn params_mut(&mut self) -> impl Iterator<Item = &mut [f32]> {
        self.layers.iter_mut().flat_map(|d| {
            [
                d.w.as_slice_mut().expect("standard layout"),
                d.b.as_slice_mut().expect("standard layout"),
            ]
        })
    }

    fn activation(&self, layer: usize) -> Activation {
        if layer + 1 == self.layers.len() {
            self.spec.output_activation
        } else {
            Activation::Relu
        }
    }

    /// Batched forward of `x` (`batch x input`); the output is `cache.output()`.
    pub fn forward<'c>(&self, x: ArrayView2<f32>, cache: &'c mut MlpCache) -> ArrayView2<'c, f32> {
        assert_eq!(x.ncols(), self.spec.input, "input width");
        cache.input_mut(&self.spec, x.nrows()).assign(&x);
        self.forward_prepared(cache);
        cache.output()
    }

    /// Batched forward of the input already written into `cache.input_mut`.
    pub fn forward_prepared(&self, cache: &mut MlpCache) {
        for (i, layer) in self.layers.iter().enumerate() {
            let (before, after) = cache.acts.split_at_mut(i + 1);
            let x = &before[i];
            let z = &mut after[0];
            // z = act(x W + b): bias and ReLU fused into the multiply's store.
            let act = self.activation(i);
            let epi = Epilogue {
                bias: Some(layer.b.as_slice().expect("standard layout")),
                relu: act == Activation::Relu,
                relu_grad_of: None,
            };
            gemm(x.view(), layer.w.view(), &mut z.view_mut(), epi);
            if act == Activation::Tanh {
                z.mapv_inplace(f32::tanh);
            }
        }
    }

    /// Backward pass after [`Mlp::forward`] on the same cache. `d_out` is the gradient of the loss
    /// with respect to the network output. Writes parameter gradients into `grads` (overwriting)
    /// if given, and the input gradient into `cache.input_grad()` if `want_input_grad`.
    pub fn backward(
        &self,
        cache: &mut MlpCache,
        d_out: ArrayView2<f32>,
        mut grads: Option<&mut MlpGrads>,
        want_input_grad: bool,
    ) {
        let n = self.layers.len();
        cache.shape_deltas();
        cache.delta[n].assign(&d_out);
        let head = self.spec.output_activation;
        if head != Activation::Identity {
            // dZ = dA * act'(A) for the output layer; below it the ReLU derivative is fused into
            // the store of dX (so `delta[i]`, 0 < i < n, holds the gradient before the ReLU).
            ndarray::Zip::from(&mut cache.delta[n])
                .and(&cache.acts[n])
                .for_each(|d, &y| *d *= head.derivative_from_output(y));
        }
        for i in (0..n).rev() {
            let layer = &self.layers[i];
            let (lower, upper) = cache.delta.split_at_mut(i + 1);
            let dz = &upper[0];
            if let Some(g) = grads.as_deref_mut() {
                let gl = &mut g.layers[i];
                gemm(
                    cache.acts[i].t(),
                    dz.view(),
                    &mut gl.w.view_mut(),
                    Epilogue::default(),
                );
                column_sums(dz.view(), &mut gl.b);
            }
            if i > 0 || want_input_grad {
                // Layers below the first end in a ReLU: fold its derivative into dX's store.
                let epi = Epilogue {
                    relu_grad_of: (i > 0).then(|| cache.acts[i].view()),
                    ..Epilogue::default()
                };
                gemm(dz.view(), layer.w.t(), &mut lower[i].view_mut(), epi);
            }
        }
    }

    /// Forward of one sample without the cache or a matrix multiply (a batch of one would pack
    /// whole weight matrices for one row). `scratch` is reused between calls. Results agree with
    /// [`Mlp::forward`] to rounding (the summation order differs).
    pub fn forward_one(&self, x: &[f32], scratch: &mut Vec<f32>) -> Vec<f32> {
        assert_eq!(x.len(), self.spec.input, "input width");
        let mut cur = x.to_vec();
        for (i, layer) in self.layers.iter().enumerate() {
            let outputs = layer.b.len();
            scratch.clear();
            scratch.extend_from_slice(layer.b.as_slice().expect("standard layout"));
            vec_mat_acc(
                &cur,
                layer.w.as_slice().expect("standard layout"),
                outputs,
                scratch,
            );
            let act = self.activation(i);
            cur.clear();
            cur.extend(scratch.iter().map(|&v| act.apply(v)));
        }
        cur
    }
}

/// Gives `a` the shape `rows x cols`, keeping its allocation where it is large enough (new
/// entries are zero; callers overwrite every entry before reading).
fn reshape(a: &mut Array2<f32>, rows: usize, cols: usize) {
    if a.dim() == (rows, cols) {
        return;
    }
    let (mut v, _) = std::mem::take(a).into_raw_vec_and_offset();
    v.resize(rows * cols, 0.0);
    *a = Array2::from_shape_vec((rows, cols), v).expect("length is rows x cols");
}

/// `out = sum of the rows of `m``, row by row in order (no allocation).
fn column_sums(m: ArrayView2<f32>, out: &mut Array1<f32>) {
    out.fill(0.0);
    for row in m.rows() {
        *out += &row;
    }
}

/// `y += x W` for a row vector `x` and row-major `W` (`x.len() x outputs`), as a sum of scaled
/// rows (no reductions, so vector width does not change the result). With AVX-512F or AVX2 + FMA
/// every output is one FMA chain over the inputs in order (the same bits on both); the portable
/// loop rounds the product and the sum apart.
fn vec_mat_acc(x: &[f32], w: &[f32], outputs: usize, y: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked above).
            unsafe { vec_mat_acc_avx512(x, w, outputs, y) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            unsafe { vec_mat_acc_avx2(x, w, outputs, y) };
            return;
        }
    }
    vec_mat_acc_generic(x, w, outputs, y);
}

/// Accumulators of [`vec_mat_acc_avx2`]: with the broadcast input and a weight vector they fit
/// the 16 ymm registers without spilling.
#[cfg(target_arch = "x86_64")]
const AVX2_BLOCK: usize = 12;

/// AVX2 + FMA `y += x W`, [`vec_mat_acc_avx512`] with 8-lane vectors: up to `8 AVX2_BLOCK`
/// outputs at a time in registers over all of `x`, zero inputs skipped, each output one FMA chain
/// over the inputs in order.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn vec_mat_acc_avx2(x: &[f32], w: &[f32], outputs: usize, y: &mut [f32]) {
    assert!(
        w.len() >= x.len() * outputs && y.len() >= outputs,
        "vec_mat_acc shapes"
    );
    let mut j0 = 0;
    while outputs - j0 >= 8 * AVX2_BLOCK {
        vec_mat_block_avx2::<AVX2_BLOCK>(x, w, outputs, j0, y, 8);
        j0 += 8 * AVX2_BLOCK;
    }
    let rest = outputs - j0;
    if rest == 0 {
        return;
    }
    let last = match rest % 8 {
        0 => 8,
        r => r,
    };
    macro_rules! dispatch {
        ($($v:literal)*) => {
            match rest.div_ceil(8) {
                $($v => vec_mat_block_avx2::<$v>(x, w, outputs, j0, y, last),)*
                _ => unreachable!("fewer than 8 AVX2_BLOCK outputs remain"),
            }
        };
    }
    dispatch!(1 2 3 4 5 6 7 8 9 10 11);
}

/// Outputs `j0 .. j0 + 8 V` (the last vector's first `last` lanes) of `y += x W`.
///
/// # Safety
/// AVX2 and FMA; `1 <= last <= 8`, `j0 + 8 (V - 1) + last <= outputs <= y.len()` and `w` holds
/// `x.len()` rows of `outputs`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn vec_mat_block_avx2<const V: usize>(
    x: &[f32],
    w: &[f32],
    outputs: usize,
    j0: usize,
    y: &mut [f32],
    last: usize,
) {
    use std::arch::x86_64::*;
    let index = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let tail = _mm256_cmpgt_epi32(_mm256_set1_epi32(last as i32), index);
    let masked = |v: usize| v == V - 1 && last < 8;
    let out = y.as_mut_ptr().add(j0);
    let mut acc = [_mm256_setzero_ps(); V];
    for (v, acc) in acc.iter_mut().enumerate() {
        *acc = if masked(v) {
            _mm256_maskload_ps(out.add(8 * v), tail)
        } else {
            _mm256_loadu_ps(out.add(8 * v))
        };
    }
    for (i, &xi) in x.iter().enumerate() {
        if xi == 0.0 {
            continue;
        }
        let xv = _mm256_set1_ps(xi);
        let row = w.as_ptr().add(i * outputs + j0);
        for (v, acc) in acc.iter_mut().enumerate() {
            let wv = if masked(v) {
                _mm256_maskload_ps(row.add(8 * v), tail)
            } else {
                _mm256_loadu_ps(row.add(8 * v))
            };
            *acc = _mm256_fmadd_ps(xv, wv, *acc);
        }
    }
    for (v, acc) in acc.iter().enumerate() {
        if masked(v) {
            _mm256_maskstore_ps(out.add(8 * v), tail, *acc);
        } else {
            _mm256_storeu_ps(out.add(8 * v), *acc);
        }
    }
}

/// AVX-512 `y += x W`: up to 256 outputs at a time held in 16 accumulators over all of `x`, so
/// `y` is read and written once per block instead of once per input; inputs that are exactly zero
/// (ReLU outputs, about half of a hidden layer) are skipped, which changes nothing for finite
/// weights. Each output is one FMA chain over the inputs in order (deterministic).
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn vec_mat_acc_avx512(x: &[f32], w: &[f32], outputs: usize, y: &mut [f32]) {
    assert!(
        w.len() >= x.len() * outputs && y.len() >= outputs,
        "vec_mat_acc shapes"
    );
    const FULL: usize = 16;
    let mut j0 = 0;
    while outputs - j0 >= 16 * FULL {
        vec_mat_block::<FULL>(x, w, outputs, j0, y, 0xFFFF);
        j0 += 16 * FULL;
    }
    let rest = outputs - j0;
    if rest == 0 {
        return;
    }
    let last = match rest % 16 {
        0 => 0xFFFF,
        r => ((1u32 << r) - 1) as u16,
    };
    macro_rules! dispatch {
        ($($v:literal)*) => {
            match rest.div_ceil(16) {
                $($v => vec_mat_block::<$v>(x, w, outputs, j0, y, last),)*
                _ => unreachable!("fewer than 256 outputs remain"),
            }
        };
    }
    dispatch!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15);
}

/// Outputs `j0 .. j0 + 16 V` (the last vector masked by `last`) of `y += x W`.
///
/// # Safety
/// AVX-512F; `last` is non-zero, `j0 + 16 (V - 1) + (lanes of last) <= outputs <= y.len()` and
/// `w` holds `x.len()` rows of `outputs`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn vec_mat_block<const V: usize>(
    x: &[f32],
    w: &[f32],
    outputs: usize,
    j0: usize,
    y: &mut [f32],
    last: u16,
) {
    use std::arch::x86_64::*;
    let mask = |v: usize| if v == V - 1 { last } else { 0xFFFF };
    let out = y.as_mut_ptr().add(j0);
    let mut acc = [_mm512_setzero_ps(); V];
    for (v, acc) in acc.iter_mut().enumerate() {
        *acc = _mm512_maskz_loadu_ps(mask(v), out.add(16 * v));
    }
    for (i, &xi) in x.iter().enumerate() {
        if xi == 0.0 {
            continue;
        }
        let xv = _mm512_set1_ps(xi);
        let row = w.as_ptr().add(i * outputs + j0);
        for (v, acc) in acc.iter_mut().enumerate() {
            let wv = _mm512_maskz_loadu_ps(mask(v), row.add(16 * v));
            *acc = _mm512_fmadd_ps(xv, wv, *acc);
        }
    }
    for (v, acc) in acc.iter().enumerate() {
        _mm512_mask_storeu_ps(out.add(16 * v), mask(v), *acc);
    }
}

#[inline(always)]
fn vec_mat_acc_generic(x: &[f32], w: &[f32], outputs: usize, y: &mut [f32]) {
    for (xi, row) in x.iter().zip(w.chunks_exact(outputs)) {
        for (yj, wij) in y.iter_mut().zip(row) {
            *yj += xi * wij;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::loss::mse;
    use rand_chacha::ChaCha8Rng;
    use rand_core::SeedableRng;

    fn net(act: Activation, hidden: Vec<usize>, seed: u64) -> Mlp {
        let spec = MlpSpec {
            input: 3,
            hidden,
            output: 2,
            output_activation: act,
        };
        Mlp::new(spec, &mut ChaCha8Rng::seed_from_u64(seed))
    }

    fn batch(rows: usize, cols: usize, seed: u64) -> Array2<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Array2::from_shape_fn((rows, cols), |_| 2.0 * uniform01(&mut rng) - 1.0)
    }

    /// MSE of the net's output to `target`, evaluated in f64 from the f32 forward.
    fn loss_of(m: &Mlp, x: &Array2<f32>, target: &Array2<f32>) -> f64 {
        let mut c = MlpCache::new();
        let y = m.forward(x.view(), &mut c).to_owned();
        mse(y.view(), target.view()).0 as f64
    }

    /// Central finite differences against the analytic gradient, for a few entries of every
    /// parameter tensor and the input.
    fn check_gradients(act: Activation, hidden: Vec<usize>) {
        let m = net(act, hidden, 3);
        let x = batch(7, 3, 4);
        let target = batch(7, 2, 5);
        let mut cache = MlpCache::new();
        let y = m.forward(x.view(), &mut cache).to_owned();
        let (_, d_out) = mse(y.view(), target.view());
        let mut grads = m.zero_grads();
        m.backward(&mut cache, d_out.view(), Some(&mut grads), true);
        // Small steps: a ReLU kink inside [p - h, p + h] would spoil the difference.
        let h = 1e-3_f32;
        let tol = |a: f64, b: f64| (a - b).abs() <= 5e-4 + 2e-2 * a.abs().max(b.abs());
        for l in 0..m.layers.len() {
            for idx in [0usize, 1, 5] {
                let mut p = m.clone();
                let n = p.layers[l].w.len();
                let k = idx % n;
                let orig = p.layers[l].w.as_slice().unwrap()[k];
                p.layers[l].w.as_slice_mut().unwrap()[k] = orig + h;
                let up = loss_of(&p, &x, &target);
                p.layers[l].w.as_slice_mut().unwrap()[k] = orig - h;
                let down = loss_of(&p, &x, &target);
                let fd = (up - down) / (2.0 * h as f64);
                let an = grads.layers[l].w.as_slice().unwrap()[k] as f64;
                assert!(
                    tol(fd, an),
                    "{act:?} layer {l} w[{k}]: fd {fd} analytic {an}"
                );
            }
            let mut p = m.clone();
            let orig = p.layers[l].b[0];
            p.layers[l].b[0] = orig + h;
            let up = loss_of(&p, &x, &target);
            p.layers[l].b[0] = orig - h;
            let down = loss_of(&p, &x, &target);
            let fd = (up - down) / (2.0 * h as f64);
            let an = grads.layers[l].b[0] as f64;
            assert!(tol(fd, an), "{act:?} layer {l} b[0]: fd {fd} analytic {an}");
        }
        for (r, c) in [(0, 0), (3, 1), (6, 2)] {
            let mut xp = x.clone();
            xp[[r, c]] += h;
            let up = loss_of(&m, &xp, &target);
            xp[[r, c]] -= 2.0 * h;
            let down = loss_of(&m, &xp, &target);
            let fd = (up - down) / (2.0 * h as f64);
            let an = cache.input_grad()[[r, c]] as f64;
            assert!(
                tol(fd, an),
                "{act:?} input [{r},{c}]: fd {fd} analytic {an}"
            );
        }
    }

    #[test]
    fn gradients_match_finite_differences_dense_only() {
        check_gradients(Activation::Identity, vec![]);
    }

    #[test]
    fn gradients_match_finite_differences_relu_hidden_identity_head() {
        check_gradients(Activation::Identity, vec![16, 8]);
    }

    #[test]
    fn gradients_match_finite_differences_relu_hidden_tanh_head() {
        check_gradients(Activation::Tanh, vec![16, 16, 8]);
    }

    #[test]
    fn same_seed_same_weights_and_batch_one_agrees_with_batched() {
        let a = net(Activation::Tanh, vec![32, 32], 9);
        assert_eq!(a, net(Activation::Tanh, vec![32, 32], 9));
        assert_ne!(a, net(Activation::Tanh, vec![32, 32], 10));
        let x = batch(5, 3, 1);
        let mut cache = MlpCache::new();
        let y = a.forward(x.view(), &mut cache).to_owned();
        let mut scratch = Vec::new();
        for r in 0..5 {
            let one = a.forward_one(x.row(r).as_slice().unwrap(), &mut scratch);
            for c in 0..2 {
                assert!((one[c] - y[[r, c]]).abs() < 1e-5);
            }
        }
    }

    /// Widths above one 256-output block and with masked tails, ReLU zeros skipped on the way.
    #[test]
    fn batch_one_agrees_with_batched_for_wide_and_ragged_layers() {
        let a = net(Activation::Tanh, vec![300, 17, 256], 4);
        let x = batch(6, 3, 2);
        let mut cache = MlpCache::new();
        let y = a.forward(x.view(), &mut cache).to_owned();
        let mut scratch = Vec::new();
        for r in 0..6 {
            let one = a.forward_one(x.row(r).as_slice().unwrap(), &mut scratch);
            for c in 0..2 {
                assert!((one[c] - y[[r, c]]).abs() < 1e-5, "{r},{c}");
            }
        }
    }

    /// With AVX-512F or AVX2 + FMA, every output of the batch-1 product is one FMA chain from
    /// the bias over the non-zero inputs in order (so both instruction sets give the same bits),
    /// for widths with full blocks, ragged tails and zero inputs.
    #[test]
    fn batch_one_product_is_one_fma_chain_per_output_on_simd_cpus() {
        #[cfg(target_arch = "x86_64")]
        {
            let simd = std::arch::is_x86_feature_detected!("avx512f")
                || (std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma"));
            if !simd {
                return;
            }
            for (inputs, outputs) in [(3, 256), (256, 256), (17, 300), (40, 5), (9, 97)] {
                let mut x = batch(1, inputs, 1).into_raw_vec_and_offset().0;
                for v in x.iter_mut().step_by(3) {
                    *v = 0.0;
                }
                let w = batch(inputs, outputs, 2).into_raw_vec_and_offset().0;
                let bias = batch(1, outputs, 3).into_raw_vec_and_offset().0;
                let mut y = bias.clone();
                vec_mat_acc(&x, &w, outputs, &mut y);
                for (j, &got) in y.iter().enumerate() {
                    let chain = x
                        .iter()
                        .enumerate()
                        .filter(|(_, &xi)| xi != 0.0)
                        .fold(bias[j], |s, (i, &xi)| xi.mul_add(w[i * outputs + j], s));
                    assert_eq!(got.to_bits(), chain.to_bits(), "{inputs}x{outputs} [{j}]");
                }
            }
        }
    }

    #[test]
    fn default_init_is_bounded_by_fan_in() {
        let m = net(Activation::Tanh, vec![256], 1);
        let bound = 1.0 / 3f32.sqrt();
        assert!(m.layers[0].w.iter().all(|w| w.abs() <= bound));
        assert!(m.layers[0].w.iter().any(|w| w.abs() > 0.9 * bound));
        assert_eq!(m.n_params(), 3 * 256 + 256 + 256 * 2 + 2);
    }
}
