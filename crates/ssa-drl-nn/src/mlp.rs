//! Multilayer perceptron: dense layers `z = x W + b` with ReLU between them and a chosen output
//! activation, batched forward with a reusable cache, backward to parameter and input gradients.
//!
//! Layout: a batch is a row-major `batch x features` matrix; `W` is `inputs x outputs`, so a
//! layer is one matrix multiply ([`crate::kernels`]: AVX-512 or AVX2 kernels with the bias and
//! ReLU fused into the store, `matrixmultiply` elsewhere; single-threaded, hence deterministic). Backward per
//! layer, with `dA` the gradient of the loss with respect to the layer's output after its
//! activation: `dZ = dA * act'(A)`, `dW = X^T dZ`, `db = sum_rows dZ`, `dX = dZ W^T` (the ReLU
//! derivative of the layer below fused into the store of `dX`).

use ndarray::{Array1, Array2, ArrayView2};

use crate::kernels::{gemm, vec_mat_acc, Epilogue};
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
    pub(crate) fn init(inputs: usize, outputs: usize, rng: &mut impl Rng) -> Dense {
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
    /// Parameter tensors as flat slices, in the order of [`Mlp::tensors`].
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
    pub(crate) fn input_mut(&mut self, spec: &MlpSpec, batch: usize) -> &mut Array2<f32> {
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
    pub(crate) fn params_mut(&mut self) -> impl Iterator<Item = &mut [f32]> {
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
    pub(crate) fn forward_prepared(&self, cache: &mut MlpCache) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loss::mse;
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

    #[test]
    fn default_init_is_bounded_by_fan_in() {
        let m = net(Activation::Tanh, vec![256], 1);
        let bound = 1.0 / 3f32.sqrt();
        assert!(m.layers[0].w.iter().all(|w| w.abs() <= bound));
        assert!(m.layers[0].w.iter().any(|w| w.abs() > 0.9 * bound));
        assert_eq!(m.n_params(), 3 * 256 + 256 + 256 * 2 + 2);
    }
}
