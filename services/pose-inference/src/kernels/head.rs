//! A head computed only where it is read. MoveNet's regression and offset heads (a 3x3
//! depthwise conv, a 1x1 conv with its bias and ReLU, a 1x1 conv with its bias) are computed
//! by tract over all 48x48 cells and then read by a `GatherNd` at 1 and 17 of them: 25.6 M of
//! MoveNet's multiply-adds, 2304 cells' worth, for 18 cells. This op takes the head's input
//! and the `GatherNd`'s indices and computes the chain at the indexed cells only (5,784
//! multiply-adds a cell), in f32 as tract does.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;

use super::depthwise::{Geometry, Layout};

/// One 1x1 conv of the chain: `[out][in]` weights, a bias per output, and the clamp that
/// follows it.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    pub inputs: usize,
    pub outputs: usize,
    pub weights: Vec<f32>,
    pub bias: Vec<f32>,
    pub clamp: Option<(f32, f32)>,
}

impl Dense {
    pub fn new(
        inputs: usize,
        outputs: usize,
        weights: Vec<f32>,
        bias: Vec<f32>,
        clamp: Option<(f32, f32)>,
    ) -> TractResult<Dense> {
        ensure!(
            inputs > 0 && weights.len() == inputs * outputs && bias.len() == outputs,
            "a {inputs} -> {outputs} 1x1 conv needs {} weights and {outputs} biases, got {} and {}",
            inputs * outputs,
            weights.len(),
            bias.len()
        );
        Ok(Dense {
            inputs,
            outputs,
            weights,
            bias,
            clamp,
        })
    }

    fn apply(&self, x: &[f32], y: &mut Vec<f32>) {
        y.clear();
        y.extend(
            self.weights
                .chunks_exact(self.inputs)
                .zip(&self.bias)
                .map(|(w, b)| {
                    let v = w.iter().zip(x).fold(*b, |s, (w, x)| s + w * x);
                    match self.clamp {
                        Some((lo, hi)) => v.max(lo).min(hi),
                        None => v,
                    }
                }),
        );
    }
}

/// A stride-1 3x3 depthwise conv over a CHW input (`[c, h, w]` or `[1, c, h, w]`), then
/// [`Dense`] layers, evaluated at the cells input 1 names: `[n, 3]` indices `(0, y, x)` into
/// the chain's `[1, h, w, out]` output, as `GatherNd` reads it. The output is `[n, out]`.
#[derive(Debug, Clone, PartialEq)]
pub struct GatheredHead {
    pub geometry: Geometry,
    /// `[channel][tap]`
    pub kernel: Vec<f32>,
    pub bias: Vec<f32>,
    pub layers: Vec<Dense>,
}

impl Eq for GatheredHead {}

impl GatheredHead {
    pub fn new(
        geometry: Geometry,
        kernel: Vec<f32>,
        bias: Vec<f32>,
        layers: Vec<Dense>,
    ) -> TractResult<GatheredHead> {
        geometry.check()?;
        let c = geometry.channels;
        ensure!(
            geometry.layout == Layout::Chw
                && geometry.stride == 1
                && geometry.input_hw == geometry.output_hw,
            "a gathered head's depthwise conv is CHW, stride 1, same size: {geometry:?}"
        );
        ensure!(
            kernel.len() == 9 * c && bias.len() == c,
            "a depthwise conv of {c} channels needs {} weights and {c} biases, got {} and {}",
            9 * c,
            kernel.len(),
            bias.len()
        );
        let mut width = c;
        for (i, l) in layers.iter().enumerate() {
            ensure!(
                l.inputs == width,
                "layer {i} takes {} values, the one before gives {width}",
                l.inputs
            );
            width = l.outputs;
        }
        ensure!(!layers.is_empty(), "a gathered head needs a 1x1 conv");
        Ok(GatheredHead {
            geometry,
            kernel,
            bias,
            layers,
        })
    }

    fn outputs(&self) -> usize {
        self.layers.last().map_or(0, |l| l.outputs)
    }

    fn check_input(&self, shape: &[usize]) -> TractResult<()> {
        let g = &self.geometry;
        let want = [g.channels, g.input_hw[0], g.input_hw[1]];
        match shape {
            [1, rest @ ..] | rest if rest == want => Ok(()),
            _ => bail!("RefsenseGatheredHead of {want:?} (CHW): input {shape:?}"),
        }
    }

    /// `x` `[c][h][w]`; `cells` the `(batch, y, x)` of each output row; `y` `[n][out]`.
    pub fn run(&self, x: &[f32], cells: &[[i64; 3]], y: &mut [f32]) -> TractResult<()> {
        let g = &self.geometry;
        let ([h, w], c, out) = (g.input_hw, g.channels, self.outputs());
        ensure!(x.len() == c * h * w && y.len() == cells.len() * out);
        let (mut a, mut b) = (Vec::with_capacity(c), Vec::new());
        for (cell, row) in cells.iter().zip(y.chunks_exact_mut(out)) {
            let [batch, cy, cx] = *cell;
            let (Ok(cy), Ok(cx)) = (usize::try_from(cy), usize::try_from(cx)) else {
                bail!("RefsenseGatheredHead: cell {cell:?} outside [1, {h}, {w}]");
            };
            ensure!(
                batch == 0 && cy < h && cx < w,
                "RefsenseGatheredHead: cell {cell:?} outside [1, {h}, {w}]"
            );
            a.clear();
            for ch in 0..c {
                let plane = &x[ch * h * w..][..h * w];
                let taps = &self.kernel[ch * 9..][..9];
                let mut v = self.bias[ch];
                for (t, k) in taps.iter().enumerate() {
                    if let Some([r, col]) = g.tap([cy, cx], t) {
                        v += k * plane[r * w + col];
                    }
                }
                a.push(v);
            }
            for l in &self.layers {
                l.apply(&a, &mut b);
                std::mem::swap(&mut a, &mut b);
            }
            row.copy_from_slice(&a);
        }
        Ok(())
    }
}

impl Op for GatheredHead {
    fn name(&self) -> StaticName {
        "RefsenseGatheredHead".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        let widths: Vec<usize> = self.layers.iter().map(|l| l.outputs).collect();
        Ok(vec![format!(
            "{:?}, then 1x1 convs to {widths:?}, at the gathered cells",
            self.geometry
        )])
    }

    fn validation(&self) -> Validation {
        Validation::Rounding
    }

    op_as_typed_op!();
}

impl EvalOp for GatheredHead {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let (x, indices) = args_2!(inputs);
        self.check_input(x.shape())?;
        ensure!(
            indices.rank() == 2 && indices.shape()[1] == 3,
            "RefsenseGatheredHead: indices {:?}, expected [n, 3]",
            indices.shape()
        );
        let indices = indices.cast_to::<i64>()?;
        let cells: Vec<[i64; 3]> = indices
            .try_as_plain_ram()?
            .as_slice::<i64>()?
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        let mut y = Tensor::zero::<f32>(&[cells.len(), self.outputs()])?;
        self.run(
            x.try_as_plain_ram()?.as_slice::<f32>()?,
            &cells,
            y.try_as_plain_ram_mut()?.as_slice_mut::<f32>()?,
        )?;
        Ok(tvec!(y.into_tvalue()))
    }
}

impl TypedOp for GatheredHead {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        ensure!(
            inputs.len() == 2 && inputs[0].datum_type == f32::datum_type(),
            "RefsenseGatheredHead takes an f32 input and indices, got {inputs:?}"
        );
        if let Some(shape) = inputs[0].shape.as_concrete() {
            self.check_input(shape)?;
        }
        let idx = &inputs[1].shape;
        ensure!(
            idx.rank() == 2 && idx[1] == 3.to_dim(),
            "RefsenseGatheredHead: indices {idx:?}, expected [n, 3]"
        );
        Ok(tvec!(f32::fact([idx[0].clone(), self.outputs().to_dim()])))
    }

    as_op!();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geometry(c: usize, h: usize, w: usize) -> Geometry {
        Geometry {
            layout: Layout::Chw,
            channels: c,
            input_hw: [h, w],
            output_hw: [h, w],
            stride: 1,
            pad_before: [1, 1],
        }
    }

    #[test]
    fn a_cell_is_its_taps_then_each_layer() {
        // 1 channel, 3 x 4, value = 10 r + col; the kernel picks the centre tap twice and the
        // tap right of it once; then y = relu(2 v - 30), then z = [y, -y + 1]
        let x: Vec<f32> = (0..12).map(|i| (10 * (i / 4) + i % 4) as f32).collect();
        let mut kernel = vec![0.0; 9];
        kernel[4] = 2.0;
        kernel[5] = 1.0;
        let layers = vec![
            Dense::new(1, 1, vec![2.0], vec![-30.0], Some((0.0, f32::INFINITY))).unwrap(),
            Dense::new(1, 2, vec![1.0, -1.0], vec![0.0, 1.0], None).unwrap(),
        ];
        let op = GatheredHead::new(geometry(1, 3, 4), kernel, vec![0.5], layers).unwrap();
        let mut y = vec![f32::NAN; 6];
        // (1, 1): 2 * 11 + 12 + 0.5 = 34.5 -> 39; (2, 3): 2 * 23 + padding + 0.5 = 46.5 -> 63;
        // (0, 0): 2 * 0 + 1 + 0.5 = 1.5 -> relu(-27) = 0
        op.run(&x, &[[0, 1, 1], [0, 2, 3], [0, 0, 0]], &mut y)
            .unwrap();
        assert_eq!(y, [39.0, -38.0, 63.0, -62.0, 0.0, 1.0]);
    }

    #[test]
    fn cells_outside_the_plane_and_wrong_shapes_are_refused() {
        let layers = vec![Dense::new(2, 1, vec![1.0; 2], vec![0.0], None).unwrap()];
        let op = GatheredHead::new(geometry(2, 3, 4), vec![1.0; 18], vec![0.0; 2], layers).unwrap();
        let x = vec![1.0; 24];
        let mut y = vec![0.0; 1];
        for cell in [[0, 3, 0], [0, 0, 4], [1, 0, 0], [0, -1, 0]] {
            let e = op.run(&x, &[cell], &mut y).unwrap_err().to_string();
            assert!(e.contains("outside [1, 3, 4]"), "{cell:?}: {e}");
        }
        assert!(op.check_input(&[1, 2, 3, 4]).is_ok() && op.check_input(&[2, 3, 4]).is_ok());
        assert!(op.check_input(&[3, 4, 2]).is_err());
        let wide = vec![Dense::new(3, 1, vec![1.0; 3], vec![0.0], None).unwrap()];
        let e = GatheredHead::new(geometry(2, 3, 4), vec![1.0; 18], vec![0.0; 2], wide);
        assert!(e.unwrap_err().to_string().contains("takes 3 values"));
    }
}
