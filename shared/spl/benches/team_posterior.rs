//! The team test's cost: `TeamModel::ours_probability` (a posterior over a 0.5 m grid of a
//! 50 x 50 m square) for 2, 4 and 7 robots' sightings, with and without their two rival
//! directions each (every rival adds a von Mises term per grid cell), and with the rivals under
//! the shipped model (its bearings' fall-off with distance, `bearing_range_m`, adds a division
//! per sighting and cell). team-comms runs it once per agreement, and again for every
//! announcement while it is unsure, in its event loop. Prints the median of
//! `BENCH_ITERATIONS` (default 200) runs of each case, measured side by side in one process,
//! and each case's ratio to the case without rivals.

use std::hint::black_box;
use std::time::Instant;

use refsense_spl::field::{Field, Sighting, TeamModel};

fn sightings(n: usize, rivals: bool) -> Vec<Sighting> {
    // Robots spread over our field, all hearing a whistle on the next field at (11.9, 1).
    (0..n)
        .map(|k| {
            let (x, y) = (-4.0 + 1.3 * k as f32, -2.5 + 0.8 * (k % 4) as f32);
            let bearing = (1.0 - y).atan2(11.9 - x);
            Sighting {
                x_m: x,
                y_m: y,
                bearing_rad: bearing,
                distance_m: Some((11.9 - x).hypot(1.0 - y)),
                direction_confidence: 0.4,
                rivals: if rivals {
                    [Some(bearing + 2.0), Some(bearing - 1.2)]
                } else {
                    [None; 2]
                },
            }
        })
        .collect()
}

fn median_us(iterations: usize, model: &TeamModel, s: &[Sighting]) -> f64 {
    let mut t: Vec<f64> = (0..iterations)
        .map(|_| {
            let start = Instant::now();
            black_box(model.ours_probability(&Field::SPL_2025, 0.5, black_box(s)));
            start.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn main() {
    let iterations: usize = std::env::var("BENCH_ITERATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(200);
    // The model without the fall-off (as shipped before 2026-12-24, late), and the shipped one.
    let shipped = TeamModel::default();
    let flat = TeamModel {
        bearing_range_m: f32::INFINITY,
        ..shipped
    };
    println!(
        "| sightings | without rivals, median | with 2 rivals each, median | ratio | rivals + fall-off {} m (shipped), median | ratio |",
        shipped.bearing_range_m
    );
    println!("|---|---|---|---|---|---|");
    for n in [2, 4, 7] {
        let (plain, with) = (sightings(n, false), sightings(n, true));
        // Interleaved rounds, so all cases see the same machine load.
        let (mut a, mut b, mut c) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..5 {
            a.push(median_us(iterations / 5 + 1, &flat, &plain));
            b.push(median_us(iterations / 5 + 1, &flat, &with));
            c.push(median_us(iterations / 5 + 1, &shipped, &with));
        }
        for v in [&mut a, &mut b, &mut c] {
            v.sort_by(f64::total_cmp);
        }
        let (a, b, c) = (a[2], b[2], c[2]);
        println!(
            "| {n} | {a:.0} us | {b:.0} us | x{:.2} | {c:.0} us | x{:.2} |",
            b / a,
            c / a
        );
    }
}
