//! The libtorch backend (cargo feature `tch`): [`TchMlp`] implements [`Network`] with the same
//! layers, initialisation, gradient layout, Adam and soft update as the ndarray [`Mlp`], on
//! libtorch tensors (MKL / oneDNN on the CPU, cuBLAS on CUDA).
//!
//! - Weights: a `TchMlp` is always a copy of an ndarray [`Mlp`] drawn from the cell's seeded RNG
//!   ([`TchMlp::new`]); libtorch's global RNG is never used.
//! - Forward and backward are the ndarray backend's hand-written passes expressed as tensor ops
//!   (`z = b + x W`, `dZ = dA * act'(A)`, `dW = X^T dZ`, `db = sum_rows dZ`, `dX = dZ W^T`), not
//!   autograd: no graph is recorded, nothing accumulates between calls, and the gradients are
//!   exactly the [`MlpGrads`] layout.
//! - Threads: every thread that runs these ops first sets libtorch's intra-op threads to one
//!   (`tch::set_num_threads` is per thread under OpenMP), and the inter-op pool to one once per
//!   process, so a rayon worker is one core, as with ndarray.
//! - Batches and results cross as ndarray matrices; on CUDA each forward uploads its input and
//!   downloads its output (small: a batch of observations, one or two columns).

use std::borrow::Cow;
use std::cell::Cell;
use std::sync::Once;

use ndarray::{Array2, ArrayView2};
use rand_core::SeedableRng;
use tch::{Device, Kind, Tensor};

use crate::adam::{Adam, AdamConfig};
use crate::mlp::{Activation, Dense, Mlp, MlpCache, MlpGrads, MlpSpec};
use crate::network::Network;

/// One layer's parameters: `W` (`inputs x outputs`) and `b` (`outputs`).
#[derive(Debug)]
struct Layer {
    w: Tensor,
    b: Tensor,
}

impl Layer {
    fn deep_copy(&self) -> Layer {
        Layer {
            w: self.w.copy(),
            b: self.b.copy(),
        }
    }
}

/// An MLP on libtorch tensors; see the module docs.
#[derive(Debug)]
pub struct TchMlp {
    spec: MlpSpec,
    device: Device,
    layers: Vec<Layer>,
}

impl Clone for TchMlp {
    /// A deep copy (a `Tensor` clone would share storage with the original).
    fn clone(&self) -> TchMlp {
        TchMlp {
            spec: self.spec.clone(),
            device: self.device,
            layers: self.layers.iter().map(Layer::deep_copy).collect(),
        }
    }
}

/// Parameter gradients, per layer `(dW, db)` in the shapes of the parameters.
#[derive(Debug)]
pub struct TchGrads {
    layers: Vec<Layer>,
}

impl TchGrads {
    /// Gradients given in the ndarray layout, on `device` (to step both backends' optimisers
    /// with the same gradients).
    pub fn from_mlp(grads: &MlpGrads, device: Device) -> TchGrads {
        TchGrads {
            layers: grads
                .layers
                .iter()
                .map(|d| Layer {
                    w: upload(d.w.view(), device),
                    b: upload_flat(
                        d.b.as_slice().expect("standard layout"),
                        &[d.b.len() as i64],
                        device,
                    ),
                })
                .collect(),
        }
    }
}

impl Clone for TchGrads {
    fn clone(&self) -> TchGrads {
        TchGrads {
            layers: self.layers.iter().map(Layer::deep_copy).collect(),
        }
    }
}

/// Activations of one forward pass (on the device) and the host copies of its output and of the
/// last input gradient.
#[derive(Debug, Default)]
pub struct TchCache {
    /// `acts[0]` is the input, `acts[i + 1]` the output of layer `i` after its activation.
    acts: Vec<Tensor>,
    /// Host buffer that `forward_filled` lets the caller write the input into.
    input: Array2<f32>,
    output: Array2<f32>,
    input_grad: Array2<f32>,
}

impl Clone for TchCache {
    fn clone(&self) -> TchCache {
        TchCache {
            acts: self.acts.iter().map(Tensor::copy).collect(),
            input: self.input.clone(),
            output: self.output.clone(),
            input_grad: self.input_grad.clone(),
        }
    }
}

/// Adam state on the device: first and second moments per parameter tensor and the step count.
#[derive(Debug)]
pub struct TchAdam {
    pub config: AdamConfig,
    pub t: u64,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
}

impl Clone for TchAdam {
    fn clone(&self) -> TchAdam {
        TchAdam {
            config: self.config,
            t: self.t,
            m: self.m.iter().map(Tensor::copy).collect(),
            v: self.v.iter().map(Tensor::copy).collect(),
        }
    }
}

thread_local! {
    static SINGLE_THREADED: Cell<bool> = const { Cell::new(false) };
}
static INTEROP_ONCE: Once = Once::new();

/// Makes libtorch run this thread's ops on this thread alone (see the module docs).
fn single_thread() {
    INTEROP_ONCE.call_once(|| tch::set_num_interop_threads(1));
    SINGLE_THREADED.with(|done| {
        if !done.get() {
            tch::set_num_threads(1);
            done.set(true);
        }
    });
}

/// A host matrix as a `rows x cols` f32 tensor on `device`.
fn upload(x: ArrayView2<f32>, device: Device) -> Tensor {
    let (rows, cols) = x.dim();
    let x = x.as_standard_layout();
    Tensor::from_slice(x.as_slice().expect("standard layout"))
        .view([rows as i64, cols as i64])
        .to_device(device)
}

/// A host vector as a 1-D f32 tensor on `device`.
fn upload_flat(x: &[f32], shape: &[i64], device: Device) -> Tensor {
    Tensor::from_slice(x).view(shape).to_device(device)
}

/// The tensor's values, row-major, on the host.
fn download(t: &Tensor) -> Vec<f32> {
    let t = t.to_device(Device::Cpu).contiguous();
    let n = t.numel();
    let mut out = vec![0.0_f32; n];
    t.copy_data(&mut out, n);
    out
}

/// A 2-D tensor into `dst` (reshaped if needed).
fn download_into(t: &Tensor, dst: &mut Array2<f32>) {
    let size = t.size();
    let (rows, cols) = (size[0] as usize, size[1] as usize);
    if dst.dim() != (rows, cols) {
        *dst = Array2::zeros((rows, cols));
    }
    let t = t.to_device(Device::Cpu).contiguous();
    t.copy_data(dst.as_slice_mut().expect("standard layout"), rows * cols);
}

fn zeros_like_layers(layers: &[Layer]) -> Vec<Layer> {
    layers
        .iter()
        .map(|l| Layer {
            w: l.w.zeros_like(),
            b: l.b.zeros_like(),
        })
        .collect()
}

impl TchMlp {
    /// A copy of `mlp` (weights drawn from the cell's RNG) on `device`.
    pub fn new(mlp: &Mlp, device: Device) -> TchMlp {
        single_thread();
        let layers = mlp
            .layers
            .iter()
            .map(|d| Layer {
                w: upload(d.w.view(), device),
                b: upload_flat(
                    d.b.as_slice().expect("standard layout"),
                    &[d.b.len() as i64],
                    device,
                ),
            })
            .collect();
        TchMlp {
            spec: mlp.spec().clone(),
            device,
            layers,
        }
    }

    pub fn device(&self) -> Device {
        self.device
    }

    fn activation(&self, layer: usize) -> Activation {
        if layer + 1 == self.layers.len() {
            self.spec.output_activation
        } else {
            Activation::Relu
        }
    }

    /// Forward of `x` (already on the device), keeping every activation in `cache`.
    fn forward_tensor(&self, x: Tensor, cache: &mut TchCache) {
        let _guard = tch::no_grad_guard();
        cache.acts.clear();
        cache.acts.push(x);
        for (i, layer) in self.layers.iter().enumerate() {
            // z = b + x W, one fused addmm (the bias broadcast over the rows).
            let z = layer.b.addmm(cache.acts.last().expect("input"), &layer.w);
            let a = match self.activation(i) {
                Activation::Identity => z,
                Activation::Relu => z.relu(),
                Activation::Tanh => z.tanh(),
            };
            cache.acts.push(a);
        }
        download_into(cache.acts.last().expect("output"), &mut cache.output);
    }
}

/// `dA * act'(A)` with the derivative expressed through the activation's output `A`, as in the
/// ndarray backend (ReLU: 1 where A > 0, tanh: 1 - A^2).
fn through_activation(act: Activation, d_a: Tensor, a: &Tensor) -> Tensor {
    match act {
        Activation::Identity => d_a,
        Activation::Relu => d_a * a.gt(0.0).to_kind(Kind::Float),
        Activation::Tanh => {
            let one_minus_sq = (a * a).neg() + 1.0;
            d_a * one_minus_sq
        }
    }
}

/// A fresh ndarray network of `spec` holding `layers`. `Mlp` has no public constructor from
/// layers; its `layers` field is public, so build any network of the shape and replace them.
fn mlp_from_layers(spec: &MlpSpec, layers: Vec<Dense>) -> Mlp {
    let mut mlp = Mlp::new(spec.clone(), &mut rand_chacha::ChaCha8Rng::seed_from_u64(0));
    assert!(
        mlp.layers
            .iter()
            .zip(&layers)
            .all(|(a, b)| a.w.dim() == b.w.dim() && a.b.len() == b.b.len()),
        "layer shapes"
    );
    mlp.layers = layers;
    mlp
}

fn dense_from(layer: &Layer) -> Dense {
    let size = layer.w.size();
    let (inputs, outputs) = (size[0] as usize, size[1] as usize);
    Dense {
        w: Array2::from_shape_vec((inputs, outputs), download(&layer.w)).expect("W shape"),
        b: ndarray::Array1::from_vec(download(&layer.b)),
    }
}

impl Network for TchMlp {
    type Cache = TchCache;
    type Grads = TchGrads;
    type Optimizer = TchAdam;
    type Device = Device;

    fn from_mlp(mlp: &Mlp, device: &Device) -> TchMlp {
        TchMlp::new(mlp, *device)
    }

    fn to_mlp(&self) -> Cow<'_, Mlp> {
        let layers = self.layers.iter().map(dense_from).collect();
        Cow::Owned(mlp_from_layers(&self.spec, layers))
    }

    fn load_mlp(&mut self, mlp: &Mlp) {
        assert_eq!(&self.spec, mlp.spec(), "network shapes");
        *self = TchMlp::new(mlp, self.device);
    }

    fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    fn forward<'c>(&self, x: ArrayView2<f32>, cache: &'c mut TchCache) -> ArrayView2<'c, f32> {
        assert_eq!(x.ncols(), self.spec.input, "input width");
        single_thread();
        self.forward_tensor(upload(x, self.device), cache);
        cache.output.view()
    }

    fn forward_filled<'c>(
        &self,
        batch: usize,
        fill: impl FnOnce(&mut Array2<f32>),
        cache: &'c mut TchCache,
    ) -> ArrayView2<'c, f32> {
        single_thread();
        if cache.input.dim() != (batch, self.spec.input) {
            cache.input = Array2::zeros((batch, self.spec.input));
        }
        fill(&mut cache.input);
        let x = upload(cache.input.view(), self.device);
        self.forward_tensor(x, cache);
        cache.output.view()
    }

    fn forward_one(&self, x: &[f32]) -> Vec<f32> {
        let row = ArrayView2::from_shape((1, x.len()), x).expect("one row");
        let mut cache = TchCache::default();
        self.forward(row, &mut cache).iter().copied().collect()
    }

    fn backward(
        &self,
        cache: &mut TchCache,
        d_out: ArrayView2<f32>,
        mut grads: Option<&mut TchGrads>,
        want_input_grad: bool,
    ) {
        single_thread();
        let _guard = tch::no_grad_guard();
        let n = self.layers.len();
        assert_eq!(cache.acts.len(), n + 1, "backward after forward");
        let mut delta = upload(d_out, self.device);
        for i in (0..n).rev() {
            let dz = through_activation(self.activation(i), delta, &cache.acts[i + 1]);
            if let Some(g) = grads.as_deref_mut() {
                g.layers[i] = Layer {
                    w: cache.acts[i].tr().mm(&dz),
                    b: dz.sum_dim_intlist([0_i64].as_slice(), false, Kind::Float),
                };
            }
            if i == 0 && !want_input_grad {
                break;
            }
            delta = dz.mm(&self.layers[i].w.tr());
            if i == 0 {
                download_into(&delta, &mut cache.input_grad);
            }
        }
    }

    fn input_grad(cache: &TchCache) -> ArrayView2<'_, f32> {
        cache.input_grad.view()
    }

    fn with_agent_cache<R>(_cache: &mut MlpCache, f: impl FnOnce(&mut TchCache) -> R) -> R {
        f(&mut TchCache::default())
    }

    fn zero_grads(&self) -> TchGrads {
        TchGrads {
            layers: zeros_like_layers(&self.layers),
        }
    }

    fn grads_to_mlp(&self, grads: &TchGrads) -> MlpGrads {
        MlpGrads {
            layers: grads.layers.iter().map(dense_from).collect(),
        }
    }

    fn adam(&self, config: AdamConfig) -> TchAdam {
        let zeros = || {
            self.layers
                .iter()
                .flat_map(|l| [l.w.zeros_like(), l.b.zeros_like()])
                .collect()
        };
        TchAdam {
            config,
            t: 0,
            m: zeros(),
            v: zeros(),
        }
    }

    /// The ndarray backend's Adam (PyTorch's update form) element-wise on tensors, with the
    /// coefficients computed exactly as there.
    fn adam_step(&mut self, opt: &mut TchAdam, grads: &TchGrads) {
        single_thread();
        let _guard = tch::no_grad_guard();
        opt.t += 1;
        let c = opt.config;
        let bc1 = 1.0 - (c.beta1 as f64).powi(opt.t as i32);
        let bc2 = 1.0 - (c.beta2 as f64).powi(opt.t as i32);
        let step_size = f64::from((c.lr as f64 / bc1) as f32);
        let inv_sqrt_bc2 = f64::from((1.0 / bc2.sqrt()) as f32);
        let (b1, b2) = (f64::from(c.beta1), f64::from(c.beta2));
        let (one_b1, one_b2) = (f64::from(1.0 - c.beta1), f64::from(1.0 - c.beta2));
        let params = self.layers.iter_mut().flat_map(|l| [&mut l.w, &mut l.b]);
        let gs = grads.layers.iter().flat_map(|l| [&l.w, &l.b]);
        for (((p, g), m), v) in params.zip(gs).zip(&mut opt.m).zip(&mut opt.v) {
            // m <- b1 m + (1 - b1) g; v <- b2 v + (1 - b2) g^2
            let _ = m.g_mul_scalar_(b1);
            let _ = m.g_add_(&(g * one_b1));
            let _ = v.g_mul_scalar_(b2);
            let _ = v.g_add_(&(g * one_b2 * g));
            // p <- p - step_size m / (sqrt(v) / sqrt(bc2) + eps)
            let denom = v.sqrt() * inv_sqrt_bc2 + f64::from(c.eps);
            let _ = p.g_sub_(&(&*m * step_size / denom));
        }
    }

    fn adam_to_cpu(opt: &TchAdam) -> Cow<'_, Adam> {
        Cow::Owned(Adam {
            config: opt.config,
            t: opt.t,
            m: opt.m.iter().map(download).collect(),
            v: opt.v.iter().map(download).collect(),
        })
    }

    fn adam_load(opt: &mut TchAdam, state: &Adam) {
        assert_eq!(opt.m.len(), state.m.len(), "optimiser shapes");
        let to_device = |host: &[Vec<f32>], like: &[Tensor]| -> Vec<Tensor> {
            host.iter()
                .zip(like)
                .map(|(h, t)| {
                    assert_eq!(h.len(), t.numel(), "optimiser shapes");
                    upload_flat(h, &t.size(), t.device())
                })
                .collect()
        };
        let m = to_device(&state.m, &opt.m);
        let v = to_device(&state.v, &opt.v);
        (opt.config, opt.t, opt.m, opt.v) = (state.config, state.t, m, v);
    }

    fn soft_update(&mut self, online: &TchMlp, tau: f32) {
        single_thread();
        let _guard = tch::no_grad_guard();
        let keep = f64::from(1.0 - tau);
        let targets = self.layers.iter_mut().flat_map(|l| [&mut l.w, &mut l.b]);
        let sources = online.layers.iter().flat_map(|l| [&l.w, &l.b]);
        for (t, o) in targets.zip(sources) {
            // t <- tau o + (1 - tau) t
            let _ = t.g_mul_scalar_(keep);
            let _ = t.g_add_(&(o * f64::from(tau)));
        }
    }
}
