//! Checkpoints: named f32 tensors and string metadata in a safetensors file
//! (<https://github.com/huggingface/safetensors>: an 8-byte little-endian header length, a JSON
//! header of names, dtypes, shapes and byte offsets, then the raw little-endian data), so a trained
//! actor can be read by PyTorch, numpy or another copy of this tool.
//!
//! Naming, for a network stored under `net` (e.g. `actor`, `critic_target`):
//! - `net.l{i}.w`: layer `i`'s weight, shape `[inputs, outputs]` (note: the transpose of
//!   PyTorch's `nn.Linear.weight`); `net.l{i}.b`: its bias, shape `[outputs]`;
//! - `net.adam.m.{k}`, `net.adam.v.{k}`: Adam's moments of the `k`-th tensor (W, b alternating,
//!   layer by layer), flat; metadata `net.adam.t`: Adam's step count.
//!
//! Agents add metadata such as `format`, `algorithm` and hyperparameters. Loading checks every
//! shape against the network it restores into.

use std::collections::BTreeMap;

use safetensors::tensor::Dtype;
use safetensors::SafeTensors;

use crate::{Activation, Adam, Mlp, MlpSpec};

/// An in-memory checkpoint: tensors by name and metadata.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TensorStore {
    pub tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    pub metadata: BTreeMap<String, String>,
}

impl TensorStore {
    pub fn new() -> TensorStore {
        TensorStore::default()
    }

    pub fn put(&mut self, name: String, shape: Vec<usize>, data: &[f32]) {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        self.tensors.insert(name, (shape, data.to_vec()));
    }

    pub fn put_mlp(&mut self, prefix: &str, net: &Mlp) {
        for (i, layer) in net.layers.iter().enumerate() {
            let w = layer.w.as_slice().expect("standard layout");
            let b = layer.b.as_slice().expect("standard layout");
            self.put(format!("{prefix}.l{i}.w"), layer.w.shape().to_vec(), w);
            self.put(format!("{prefix}.l{i}.b"), vec![b.len()], b);
        }
    }

    pub fn put_adam(&mut self, prefix: &str, adam: &Adam) {
        for (k, (m, v)) in adam.m.iter().zip(&adam.v).enumerate() {
            self.put(format!("{prefix}.adam.m.{k}"), vec![m.len()], m);
            self.put(format!("{prefix}.adam.v.{k}"), vec![v.len()], v);
        }
        self.metadata
            .insert(format!("{prefix}.adam.t"), adam.t.to_string());
    }

    /// The tensor `name`, which must have `shape`.
    pub fn get(&self, name: &str, shape: &[usize]) -> Result<&[f32], String> {
        match self.tensors.get(name) {
            None => Err(format!("tensor `{name}` missing")),
            Some((s, _)) if s != shape => Err(format!(
                "tensor `{name}` has shape {s:?}, the network needs {shape:?}"
            )),
            Some((_, d)) => Ok(d),
        }
    }

    pub fn meta(&self, key: &str) -> Result<&str, String> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| format!("metadata `{key}` missing"))
    }

    /// Overwrites `net`'s weights with the stored ones.
    pub fn load_mlp(&self, prefix: &str, net: &mut Mlp) -> Result<(), String> {
        for (i, layer) in net.layers.iter_mut().enumerate() {
            let w = self.get(&format!("{prefix}.l{i}.w"), layer.w.shape())?;
            layer
                .w
                .as_slice_mut()
                .expect("standard layout")
                .copy_from_slice(w);
            let b = self.get(&format!("{prefix}.l{i}.b"), layer.b.shape())?;
            layer
                .b
                .as_slice_mut()
                .expect("standard layout")
                .copy_from_slice(b);
        }
        if self
            .tensors
            .contains_key(&format!("{prefix}.l{}.w", net.layers.len()))
        {
            return Err(format!("`{prefix}` has more layers than the network"));
        }
        Ok(())
    }

    /// The network stored under `prefix`, its widths read from the tensors' shapes (ReLU hidden
    /// layers, `output_activation` on the last).
    pub fn mlp_by_shapes(
        &self,
        prefix: &str,
        output_activation: Activation,
    ) -> Result<Mlp, String> {
        let mut widths = Vec::new();
        let mut layer = 0;
        while let Some((shape, _)) = self.tensors.get(&format!("{prefix}.l{layer}.w")) {
            match shape.as_slice() {
                &[inputs, outputs] if widths.last().is_none_or(|&w| w == inputs) => {
                    if widths.is_empty() {
                        widths.push(inputs);
                    }
                    widths.push(outputs);
                }
                _ => {
                    return Err(format!(
                        "tensor `{prefix}.l{layer}.w` has shape {shape:?}: not a layer after \
                         the previous one"
                    ))
                }
            }
            layer += 1;
        }
        if widths.len() < 2 {
            return Err(format!("network `{prefix}` missing"));
        }
        let spec = MlpSpec {
            input: widths[0],
            hidden: widths[1..widths.len() - 1].to_vec(),
            output: widths[widths.len() - 1],
            output_activation,
        };
        // The weights overwrite the initial ones; the RNG only sizes the layers.
        let mut rng = <rand_chacha::ChaCha8Rng as rand_core::SeedableRng>::seed_from_u64(0);
        let mut net = Mlp::new(spec, &mut rng);
        self.load_mlp(prefix, &mut net)?;
        Ok(net)
    }

    /// Overwrites `adam`'s moments and step count with the stored ones.
    pub fn load_adam(&self, prefix: &str, adam: &mut Adam) -> Result<(), String> {
        for (k, (m, v)) in adam.m.iter_mut().zip(adam.v.iter_mut()).enumerate() {
            let (mn, vn) = (m.len(), v.len());
            m.copy_from_slice(self.get(&format!("{prefix}.adam.m.{k}"), &[mn])?);
            v.copy_from_slice(self.get(&format!("{prefix}.adam.v.{k}"), &[vn])?);
        }
        let key = format!("{prefix}.adam.t");
        adam.t = self
            .meta(&key)?
            .parse()
            .map_err(|e| format!("metadata `{key}`: {e}"))?;
        Ok(())
    }

    /// The safetensors bytes, written here rather than by `safetensors::serialize`, whose
    /// metadata is a `HashMap` serialized in random order: with names, metadata keys and tensors in
    /// sorted order, equal stores give equal bytes (checkpoints are bit-identical run to run).
    pub fn to_bytes(&self) -> Result<Vec<u8>, String> {
        let json = |s: &str| serde_json::to_string(s).expect("a string serializes");
        let mut entries = Vec::with_capacity(self.tensors.len() + 1);
        if !self.metadata.is_empty() {
            let meta: Vec<String> = self
                .metadata
                .iter()
                .map(|(k, v)| format!("{}:{}", json(k), json(v)))
                .collect();
            entries.push(format!("\"__metadata__\":{{{}}}", meta.join(",")));
        }
        let mut offset = 0usize;
        for (name, (shape, data)) in &self.tensors {
            if shape.iter().product::<usize>() != data.len() {
                return Err(format!(
                    "tensor `{name}`: shape {shape:?} does not hold {} values",
                    data.len()
                ));
            }
            let end = offset + 4 * data.len();
            let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
            entries.push(format!(
                "{}:{{\"dtype\":\"F32\",\"shape\":[{}],\"data_offsets\":[{offset},{end}]}}",
                json(name),
                dims.join(",")
            ));
            offset = end;
        }
        let mut header = format!("{{{}}}", entries.join(",")).into_bytes();
        // The format pads the header with spaces so the data starts 8-byte aligned.
        header.resize(header.len().next_multiple_of(8), b' ');
        let mut bytes = Vec::with_capacity(8 + header.len() + offset);
        bytes.extend_from_slice(&(header.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&header);
        for (_, data) in self.tensors.values() {
            bytes.extend(data.iter().flat_map(|x| x.to_le_bytes()));
        }
        Ok(bytes)
    }

    pub fn from_bytes(buffer: &[u8]) -> Result<TensorStore, String> {
        let st = SafeTensors::deserialize(buffer).map_err(|e| e.to_string())?;
        let (_, header) = SafeTensors::read_metadata(buffer).map_err(|e| e.to_string())?;
        let mut store = TensorStore::new();
        for (name, view) in st.tensors() {
            if view.dtype() != Dtype::F32 {
                return Err(format!(
                    "tensor `{name}` is {:?}, expected F32",
                    view.dtype()
                ));
            }
            let data = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            store.tensors.insert(name, (view.shape().to_vec(), data));
        }
        if let Some(meta) = header.metadata() {
            store.metadata = meta.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        }
        Ok(store)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Activation, AdamConfig, MlpSpec};
    use rand_chacha::ChaCha8Rng;
    use rand_core::SeedableRng;

    #[test]
    fn mlp_and_adam_round_trip_through_bytes() {
        let spec = MlpSpec {
            input: 3,
            hidden: vec![8, 8],
            output: 1,
            output_activation: Activation::Tanh,
        };
        let net = Mlp::new(spec.clone(), &mut ChaCha8Rng::seed_from_u64(1));
        let mut adam = Adam::for_mlp(AdamConfig::default(), &net);
        adam.t = 17;
        adam.m[2][3] = 0.5;
        adam.v[5][0] = 1e-30;
        let mut store = TensorStore::new();
        store.put_mlp("actor", &net);
        store.put_adam("actor", &adam);
        let back = TensorStore::from_bytes(&store.to_bytes().unwrap()).unwrap();
        assert_eq!(back, store);
        let mut net2 = Mlp::new(spec, &mut ChaCha8Rng::seed_from_u64(2));
        let mut adam2 = Adam::for_mlp(AdamConfig::default(), &net2);
        back.load_mlp("actor", &mut net2).unwrap();
        back.load_adam("actor", &mut adam2).unwrap();
        assert_eq!(net2, net);
        assert_eq!(adam2, adam);
    }

    #[test]
    fn equal_stores_give_equal_bytes_with_sorted_header() {
        let build = |order: &[usize]| {
            let mut store = TensorStore::new();
            for &i in order {
                store.put(format!("t{i}"), vec![2], &[i as f32, -0.5]);
                store.metadata.insert(format!("key{i}"), format!("v\"{i}"));
            }
            store
        };
        let (a, b) = (build(&[0, 1, 2, 3]), build(&[3, 1, 0, 2]));
        let bytes = a.to_bytes().unwrap();
        assert_eq!(bytes, b.to_bytes().unwrap());
        let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        assert_eq!(header_len % 8, 0, "data starts 8-byte aligned");
        let header = std::str::from_utf8(&bytes[8..8 + header_len]).unwrap();
        let pos = |s: &str| header.find(s).unwrap();
        assert!(pos("\"key0\"") < pos("\"key3\"") && pos("\"t0\"") < pos("\"t3\""));
        assert_eq!(TensorStore::from_bytes(&bytes).unwrap(), a);
    }

    #[test]
    fn shape_mismatch_is_named() {
        let mk = |h: usize| {
            let spec = MlpSpec {
                input: 3,
                hidden: vec![h],
                output: 1,
                output_activation: Activation::Identity,
            };
            Mlp::new(spec, &mut ChaCha8Rng::seed_from_u64(1))
        };
        let mut store = TensorStore::new();
        store.put_mlp("q", &mk(8));
        let err = store.load_mlp("q", &mut mk(16)).unwrap_err();
        assert!(err.contains("q.l0.w") && err.contains("[3, 8]"), "{err}");
    }
}
