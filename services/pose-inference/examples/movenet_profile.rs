//! Where MoveNet's time goes in tract: runs the optimised plan N times on one letterboxed real
//! frame and prints the time per op kind (median run, 1 thread), largest first.
//!
//! `cargo run --release -p pose-inference --example movenet_profile [N] [tract|all]`
//! (`tract`: tract's own plan, without refsense's kernels; `all`: every refsense kernel,
//! the 1x1 convs too, as on a CPU without FMA)

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use pose_inference::MOVENET_MODEL;
use pose_inference::kernels::Kernels;
use pose_inference::onnx::load_fixed_with;
use tract_onnx::prelude::*;

fn main() -> anyhow::Result<()> {
    let runs: usize = std::env::args().nth(1).map_or(Ok(30), |a| a.parse())?;
    let kernels = match std::env::args().nth(2).as_deref() {
        Some("tract") => Kernels::Tract,
        None | Some("refsense") => Kernels::Refsense,
        Some("all") => Kernels::RefsenseAll,
        Some(other) => anyhow::bail!("kernels: `tract`, `refsense` or `all`, not `{other}`"),
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let t_load = Instant::now();
    let (plan, replaced) = load_fixed_with(
        &root.join(MOVENET_MODEL),
        (i32::datum_type(), &[1, 192, 192, 3]),
        (f32::datum_type(), &[1, 1, 17, 3]),
        "MoveNet",
        kernels,
    )?;
    println!(
        "{kernels:?} kernels; refsense's for {replaced}; load + optimise {:.0} ms",
        t_load.elapsed().as_secs_f64() * 1e3
    );
    let img =
        image::open(root.join("models/movenet/testdata/pose2sim_cam01_f010_lb192.png"))?.to_rgb8();
    let input: Tensor = tract_ndarray::Array4::from_shape_fn((1, 192, 192, 3), |(_, y, x, c)| {
        i32::from(img.get_pixel(x as u32, y as u32)[c])
    })
    .into();
    let mut state = TypedSimpleState::new(&plan)?;
    // per op kind: one total per run
    let mut per_kind: BTreeMap<String, Vec<Duration>> = BTreeMap::new();
    // per node: one time per run
    let mut per_node: BTreeMap<usize, Vec<Duration>> = BTreeMap::new();
    let mut totals = Vec::new();
    for _ in 0..runs {
        let mut this: BTreeMap<String, Duration> = BTreeMap::new();
        let t0 = Instant::now();
        state.run_plan_with_eval(
            tvec!(input.clone().into_tvalue()),
            |ctx, st, node, inputs| {
                let t = Instant::now();
                let out = tract_onnx::tract_core::plan::eval(ctx, st, node, inputs);
                let dt = t.elapsed();
                *this.entry(node.op().name().to_string()).or_default() += dt;
                per_node.entry(node.id).or_default().push(dt);
                out
            },
        )?;
        totals.push(t0.elapsed());
        for (k, v) in this {
            per_kind.entry(k).or_default().push(v);
        }
    }
    let median = |v: &mut Vec<Duration>| {
        v.sort();
        v[v.len() / 2]
    };
    let total = median(&mut totals);
    let mut rows: Vec<(String, Duration)> = per_kind
        .into_iter()
        .map(|(k, mut v)| (k, median(&mut v)))
        .collect();
    rows.sort_by_key(|r| std::cmp::Reverse(r.1));
    let count = |name: &str| {
        plan.model()
            .nodes()
            .iter()
            .filter(|n| n.op().name() == name)
            .count()
    };
    println!(
        "MoveNet, {runs} runs, median run {:.2} ms",
        total.as_secs_f64() * 1e3
    );
    println!(
        "{:<28} {:>6} {:>10} {:>7}",
        "op", "nodes", "median ms", "share"
    );
    for (k, d) in rows {
        println!(
            "{:<28} {:>6} {:>10.3} {:>6.1}%",
            k,
            count(&k),
            d.as_secs_f64() * 1e3,
            100.0 * d.as_secs_f64() / total.as_secs_f64()
        );
    }
    if let Some(top) = std::env::var("MOVENET_PROFILE_TOP")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        let mut nodes: Vec<(usize, Duration)> = per_node
            .into_iter()
            .map(|(id, mut v)| (id, median(&mut v)))
            .collect();
        nodes.sort_by_key(|r| std::cmp::Reverse(r.1));
        println!("slowest {top} nodes");
        for (id, d) in nodes.into_iter().take(top) {
            let n = plan.model().node(id);
            println!(
                "{:>4} {:<22} {:>8.3} ms {:?} {}",
                id,
                n.op().name(),
                d.as_secs_f64() * 1e3,
                n.outputs[0].fact.shape,
                n.op().info()?.join(" ")
            );
        }
    }
    if std::env::var_os("MOVENET_PROFILE_NODES").is_some() {
        for n in plan.model().nodes() {
            let shapes: Vec<String> = n.outputs.iter().map(|o| format!("{:?}", o.fact)).collect();
            println!(
                "{:>4} {:<24} {:<40} {}",
                n.id,
                n.op().name(),
                n.name,
                shapes.join(" ")
            );
        }
    }
    Ok(())
}
