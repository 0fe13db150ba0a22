//! The covariance recursion of docs/model.md §19 as implemented (blocked products in the
//! eigenbasis of `L`) against the dense recursion computed in the test, and the modal basis:
//! keeping every mode reproduces the full path, truncating the fast modes does not.

mod common;

use common::example_model;
use drillsim::covariance::discrete::Recursion;
use drillsim::covariance::{
    CovarianceRequest, Modes, run_covariance, run_covariance_reference, setup,
};
use drillsim::model::Model;
use drillsim::output::Window;
use drillsim::simulation::RunRequest;
use faer::{Mat, c64};

fn request(model: &Model, duration: f64) -> RunRequest {
    let mut run = RunRequest::from_model(model);
    run.duration = duration;
    run.output_interval = 0.01;
    run.windows = vec![Window {
        t0: duration / 2.0,
        t1: duration,
    }];
    run
}

/// The step in the eigenbasis formed densely, as the tests' reference: `Φ̃ = Λ + Ũ G W̃` and the
/// noise column `c̃` (at step 0 the start column `Λ d̃ + b̃`).
fn dense_step(
    bs: &drillsim::covariance::ltv::EigenBasis,
    r: usize,
    s: usize,
    g: &[f64],
    first: bool,
) -> (Mat<c64>, Vec<c64>) {
    let m = bs.m;
    let phi = Mat::<c64>::from_fn(m, m, |i, j| {
        let mut v = if i == j {
            bs.lambda[i]
        } else {
            c64::new(0.0, 0.0)
        };
        for l in 0..r {
            for k in 0..s {
                v += bs.u[i * (r + 1) + l] * g[l * s + k] * bs.w[k * m + j];
            }
        }
        v
    });
    let c = (0..m)
        .map(|i| {
            if first {
                bs.lambda[i] * bs.u[i * (r + 1) + r] + bs.b[i]
            } else {
                bs.b[i]
            }
        })
        .collect();
    (phi, c)
}

/// Seven steps of `Recursion::step` on the paper case's tangent map (320 states) with random
/// time-varying Jacobians agree with `X ← Φ̃ X Φ̃ᴴ + q c̃ c̃ᴴ` formed densely in the test
/// (`Φ̃ = Λ + Ũ G W̃` in the eigenbasis, the start column at step 0), to 1e-10 of max |X|, read
/// both inside the rotating frame (every third step re-anchored, so steps 1, 2, 4, 5 are read
/// with `e > 0`) and through an output's variance; and `map_columns` (the monodromy of
/// `--stationary`) against `Φ̃ F` for random `F`.
#[test]
fn blocked_step_matches_the_dense_recursion() {
    let model = example_model("mc-s0-200.toml");
    let su = setup(&model, &request(&model, 0.002)).unwrap();
    let map = &su.map;
    let bs = &map.basis;
    let (m, r, s) = (map.m, map.writes.len(), map.reads.len());
    let s0 = 200.0;
    let q = 2.0 * std::f64::consts::PI * s0 / map.dt;
    let mut rec = Recursion::new(map, s0);
    assert!(rec.anchor_every() > 8, "{}", rec.anchor_every());
    rec.set_anchor_every(3);
    let mut seed = 11u64;
    let mut rnd = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let mut x = Mat::<c64>::zeros(m, m);
    for step in 0..7 {
        // Step 1 without time variation (the diagonal branch), the others with it.
        let g: Vec<f64> = (0..r * s)
            .map(|_| if step == 1 { 0.0 } else { 2e6 * rnd() })
            .collect();
        let (phi, c) = dense_step(bs, r, s, &g, step == 0);
        let noise = Mat::<c64>::from_fn(m, m, |i, j| c[i] * c[j].conj() * q);
        // The noise-free map of random columns: `Φ̃ F`.
        let f = Mat::<c64>::from_fn(m, m, |_, _| c64::new(rnd(), rnd()));
        let mut fv: Vec<c64> = (0..m * m).map(|k| f[(k / m, k % m)]).collect();
        rec.map_columns(&mut fv, &g);
        let pf = &phi * &f;
        let fscale = (0..m * m)
            .map(|k| pf[(k / m, k % m)].norm())
            .fold(0.0, f64::max);
        for k in 0..m * m {
            assert!(
                (fv[k] - pf[(k / m, k % m)]).norm() <= 1e-12 * fscale,
                "step {step}: Φ F at {k}"
            );
        }
        x = &phi * &x * phi.adjoint() + noise;
        rec.step(&g);
        let scale = (0..m * m)
            .map(|k| x[(k / m, k % m)].norm())
            .fold(0.0, f64::max);
        // The variance of bit speed read in the frame, against gᴴ X g with g = Vᴴ h.
        let bit_speed = [(2 * map.n + model.dofs.bit_theta, 1.0)];
        let mut gp = vec![c64::new(0.0, 0.0); m];
        let var = rec.variance(&bit_speed, &mut gp);
        let gv: Vec<c64> = (0..m)
            .map(|j| bs.v[bit_speed[0].0 * m + j].conj())
            .collect();
        let mut dense = 0.0;
        for i in 0..m {
            for j in 0..m {
                dense += (gv[i].conj() * x[(i, j)] * gv[j]).re;
            }
        }
        assert!(
            (var - dense).abs() <= 1e-9 * dense.abs().max(1e-300),
            "step {step}: variance {var:e} vs {dense:e}"
        );
        let mut copy = rec.clone();
        let xr = copy.covariance();
        for i in 0..m {
            for j in 0..m {
                let d = (xr[i * m + j] - x[(i, j)]).norm();
                assert!(
                    d <= 1e-10 * scale,
                    "step {step}, ({i}, {j}): {} vs {} (scale {scale:e})",
                    xr[i * m + j],
                    x[(i, j)]
                );
            }
        }
    }
}

/// The real block form (`blocked.rs`, docs/model.md §19) against the complex recursion in the
/// test's own dense form: twelve steps with random time-varying Jacobians (every third step
/// re-anchors the real frame, which anchors every ~106 steps by itself, so the frame is read
/// at `e > 0`), on one thread and on two. After every step the variance of random outputs over
/// the components kept (axial, torsion and either bending plane) equals `gᴴ X g` of the dense
/// `X ← Φ̃ X Φ̃ᴴ + q c̃ c̃ᴴ` within 1e-9, and the two thread counts agree bit for bit; so do
/// the same steps taken as one run in pairs of steps.
#[test]
fn real_blocks_match_the_dense_complex_recursion() {
    use drillsim::covariance::blocked::{BlockRecursion, RealBasis};
    let model = example_model("mc-s0-200.toml");
    let su = setup(&model, &request(&model, 0.002)).unwrap();
    let map = &su.map;
    let bs = &map.basis;
    let (m, r, s, n) = (map.m, map.writes.len(), map.reads.len(), map.n);
    let s0 = 200.0;
    let q = 2.0 * std::f64::consts::PI * s0 / map.dt;
    let d = model.dofs;
    let (bv, bw) = d.bit_lateral.unwrap();
    let mut seed = 29u64;
    let mut rnd = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    // Outputs: the core (bit u, u̇, θ, θ̇ and the top's rate) with each bending plane's bit
    // displacement, random coefficients.
    let core = [d.bit_u, 2 * n + d.bit_u, d.bit_theta, 2 * n + d.bit_theta];
    let outputs: Vec<Vec<(usize, f64)>> = (0..4)
        .map(|k| {
            let mut h: Vec<(usize, f64)> = core.iter().map(|&i| (i, rnd())).collect();
            h.push((if k % 2 == 0 { bv } else { bw }, 1e3 * rnd()));
            h
        })
        .collect();
    let real = RealBasis::new(map).unwrap();
    let project = |h: &[(usize, f64)]| {
        let mut out = vec![0.0; m];
        real.project_output(h, &mut out);
        out
    };
    let hreal: Vec<Vec<f64>> = outputs.iter().map(|h| project(h)).collect();
    let gs: Vec<Vec<f64>> = (0..12)
        .map(|step| {
            (0..r * s)
                .map(|_| if step == 1 { 0.0 } else { 2e6 * rnd() })
                .collect()
        })
        .collect();
    let mut one = BlockRecursion::new(&real, map.dt, s0, &hreal);
    let mut two = BlockRecursion::new(&real, map.dt, s0, &hreal);
    assert!(one.anchor_every() > 8, "{}", one.anchor_every());
    one.set_anchor_every(3);
    two.set_anchor_every(3);
    let stop = std::sync::atomic::AtomicBool::new(false);
    let g_of = |i: u64, g: &mut [f64]| g.copy_from_slice(&gs[i as usize]);
    let mut x = Mat::<c64>::zeros(m, m);
    let mut scratch = vec![0.0; m];
    // The dense variances after each step, for the run in pairs of steps below.
    let mut dense_at: Vec<Vec<f64>> = vec![Vec::new(); gs.len() + 1];
    dense_at[0] = vec![0.0; outputs.len()];
    for (step, g) in gs.iter().enumerate() {
        let (phi, c) = dense_step(bs, r, s, g, step == 0);
        x = &phi * &x * phi.adjoint() + Mat::<c64>::from_fn(m, m, |i, j| c[i] * c[j].conj() * q);
        one.step(g);
        // Two threads, one step at a time from the same state.
        let i0 = step as u64;
        let g_shift = |i: u64, gg: &mut [f64]| g_of(i + i0, gg);
        assert!(two.run(1, 2, &g_shift, &|_| false, &mut |_, _| {}, &stop));
        for (h, hr) in outputs.iter().zip(&hreal) {
            let gv: Vec<c64> = (0..m)
                .map(|j| {
                    h.iter()
                        .map(|&(idx, coef)| bs.v[idx * m + j].conj() * coef)
                        .sum()
                })
                .collect();
            let mut dense = 0.0;
            for i in 0..m {
                for j in 0..m {
                    dense += (gv[i].conj() * x[(i, j)] * gv[j]).re;
                }
            }
            dense_at[step + 1].push(dense);
            let (a, b) = (
                one.variance(hr, &mut scratch),
                two.variance(hr, &mut scratch),
            );
            assert!(
                (a - dense).abs() <= 1e-9 * dense.abs().max(1e-300),
                "step {step}: variance {a:e} vs {dense:e}"
            );
            assert_eq!(a.to_bits(), b.to_bits(), "step {step}: one vs two threads");
        }
    }
    // The same twelve steps as one run in pairs of steps (docs/model.md §19 "Pairs of steps"):
    // singles where an output (steps 5 and 8) or an anchoring (every 3rd step) ends a pair,
    // pairs elsewhere; the variances at the outputs and at the end equal the dense ones, on one
    // thread and on two, bit for bit the same.
    let mut by_threads = Vec::new();
    for threads in [1, 2] {
        let mut pairs = BlockRecursion::new(&real, map.dt, s0, &hreal);
        pairs.set_anchor_every(3);
        let mut seen = Vec::new();
        let is_output = |i: u64| i == 5 || i == 8;
        assert!(pairs.run(
            gs.len() as u64,
            threads,
            &g_of,
            &is_output,
            &mut |i, view| {
                for (k, hr) in hreal.iter().enumerate() {
                    let v = view.variance(hr, &mut vec![0.0; m]);
                    let dense = dense_at[i as usize][k];
                    assert!(
                        (v - dense).abs() <= 1e-9 * dense.abs().max(1e-300),
                        "pairs, {threads} threads, step {i}: variance {v:e} vs {dense:e}"
                    );
                    seen.push((i, v.to_bits()));
                }
            },
            &stop,
        ));
        assert_eq!(
            seen.iter()
                .map(|x| x.0)
                .collect::<std::collections::BTreeSet<_>>(),
            [5u64, 8].into_iter().collect(),
            "the outputs were not all called"
        );
        for (k, hr) in hreal.iter().enumerate() {
            let v = pairs.variance(hr, &mut scratch);
            let dense = dense_at[gs.len()][k];
            assert!(
                (v - dense).abs() <= 1e-9 * dense.abs().max(1e-300),
                "pairs, {threads} threads, end: variance {v:e} vs {dense:e}"
            );
            seen.push((gs.len() as u64, v.to_bits()));
        }
        by_threads.push(seen);
    }
    assert_eq!(by_threads[0], by_threads[1], "pairs: one vs two threads");
    // Paused on one thread before step k and taken up again on two (as the recursion beside
    // the deterministic pass does, docs/model.md §19): the same outputs, bit for bit, wherever
    // the pause falls, for the passes do not depend on it.
    use drillsim::covariance::blocked::RunUntil;
    for k in 0..=gs.len() as u64 {
        let mut split = BlockRecursion::new(&real, map.dt, s0, &hreal);
        split.set_anchor_every(3);
        let mut seen = Vec::new();
        let is_output = |i: u64| i == 5 || i == 8;
        let mut out = |i: u64, view: &drillsim::covariance::blocked::CovView<'_>| {
            for hr in &hreal {
                seen.push((i, view.variance(hr, &mut vec![0.0; m]).to_bits()));
            }
        };
        let end = gs.len() as u64;
        let first = split.run_until(end, 1, &g_of, &is_output, &mut out, &stop, &|i| i >= k);
        // A pause is asked only where a pass starts: at k itself or at the next pass' start.
        assert!(
            first == RunUntil::Paused && split.steps() >= k && split.steps() <= k + 1
                || first == RunUntil::Finished && k >= end - 1,
            "pause at {k}: {first:?} at step {}",
            split.steps()
        );
        if first == RunUntil::Paused {
            let rest = split.run_until(end, 2, &g_of, &is_output, &mut out, &stop, &|_| true);
            assert_eq!(rest, RunUntil::Finished, "two threads are not paused");
        }
        for hr in &hreal {
            seen.push((end, split.variance(hr, &mut scratch).to_bits()));
        }
        assert_eq!(seen, by_threads[0], "paused before step {k}");
    }
    // The cross block of the two bending planes is never formed.
    let comps = real.components();
    assert_eq!(comps.len(), 4, "{comps:?}");
    assert!(!one.kept().contains(&(2, 3)) && !one.kept().contains(&(3, 2)));
}

/// The modal basis (docs/model.md §19): keeping every mode (`Cutoff(∞)`, through the reduced
/// map) reproduces `Modes::All` to rounding on every channel, while dropping only the modes of
/// `L` above 3000 rad/s (12 of 320, the fast bit-on-rock modes) moves σ of WOB by far more than
/// 0.5 %: WOB and TOB carry the rock spring's fast response, so the full basis stays the path.
#[test]
fn truncating_the_fast_modes_is_not_converged() {
    let model = example_model("mc-s0-200.toml");
    let run = request(&model, 0.2);
    let sig = |modes: Modes| {
        let res = run_covariance(
            &model,
            &CovarianceRequest {
                run: run.clone(),
                s0: 200.0,
                stationary: false,
                modes,
            },
        )
        .unwrap();
        let w = res.windows[0];
        (
            res.modes,
            [
                w.std_bit_speed,
                w.std_top_speed,
                w.std_bit_axial_m,
                w.std_bit_y_m,
                w.std_bit_z_m,
                w.std_wob_n,
                w.std_tob_nm,
            ],
        )
    };
    let (m_all, all) = sig(Modes::All);
    let (m_inf, inf) = sig(Modes::Cutoff(f64::INFINITY));
    let (m_cut, cut) = sig(Modes::Cutoff(3000.0));
    assert_eq!(m_all, 320);
    assert_eq!(m_inf, 320);
    assert!(m_cut < m_all, "{m_cut}");
    for ch in 0..7 {
        assert!(all[ch] > 0.0);
        if ch == 1 {
            // Over 0.1–0.2 s the noise has not reached the top (the torsional wave takes about
            // 0.4 s): its σ is rounding (3e-8 against 6e-4 once it arrives), and the two paths
            // (real blocks for every mode, the complex recursion for a subset) round apart.
            continue;
        }
        assert!(
            (inf[ch] - all[ch]).abs() <= 1e-9 * all[ch],
            "channel {ch}: {} vs {}",
            inf[ch],
            all[ch]
        );
    }
    let wob = (cut[5] - all[5]).abs() / all[5];
    eprintln!(
        "σ WOB full {:e}, without the modes above 3000 rad/s {:e}",
        all[5], cut[5]
    );
    assert!(wob > 0.005, "{wob}");
}

/// Results bit-identical for any thread count: σ of every channel and output row of a short
/// transient on one thread and on two (the blocked products and the output quadratic forms sum
/// in a fixed order).
#[test]
fn sigma_is_bit_identical_for_one_and_two_threads() {
    let model = example_model("mc-s0-200.toml");
    let run = request(&model, 0.06);
    let std_on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            run_covariance(
                &model,
                &CovarianceRequest {
                    run: run.clone(),
                    s0: 200.0,
                    stationary: false,
                    modes: Modes::All,
                },
            )
            .unwrap()
            .std
        })
    };
    let (one, two) = (std_on(1), std_on(2));
    assert_eq!(one.len(), two.len());
    assert!(one.iter().any(|&v| v > 0.0));
    for (k, (a, b)) in one.iter().zip(&two).enumerate() {
        assert_eq!(a.to_bits(), b.to_bits(), "entry {k}: {a:e} vs {b:e}");
    }
}

/// The rotating frame over a whole run: 0.6 s of the paper case (3000 steps, 57
/// re-anchorings of the frame) give σ of every channel at every output time within 1e-8 of the
/// recursion stepped without the frame (`step_reference`, `X̃ ← Λ X̃ Λᴴ + F_L F_Rᵀ`, reads taken
/// afresh), wherever σ exceeds 1e-3 of the channel's largest (before the noise reaches the top,
/// its σ is rounding), so the frame's rounding does not build up along the run.
#[test]
fn rotating_frame_matches_the_reference_recursion_over_a_run() {
    let model = example_model("mc-s0-200.toml");
    let req = CovarianceRequest {
        run: request(&model, 0.6),
        s0: 200.0,
        stationary: false,
        modes: Modes::All,
    };
    let fast = run_covariance(&model, &req).unwrap();
    let reference = run_covariance_reference(&model, &req).unwrap();
    assert_eq!(fast.std.len(), reference.std.len());
    let mut scale = [0.0f64; 7];
    for b in reference.std.chunks(7) {
        for ch in 0..7 {
            scale[ch] = scale[ch].max(b[ch]);
        }
    }
    let mut checked = 0;
    for (row, (a, b)) in fast
        .std
        .chunks(7)
        .zip(reference.std.chunks(7))
        .enumerate()
        .skip(1)
    {
        for ch in 0..7 {
            // Rows where the noise has not reached the channel yet carry σ at rounding level.
            if b[ch] < 1e-3 * scale[ch] {
                continue;
            }
            assert!(
                (a[ch] / b[ch] - 1.0).abs() < 1e-8,
                "row {row}, channel {ch}: {} vs {}",
                a[ch],
                b[ch]
            );
            checked += 1;
        }
    }
    eprintln!("{checked} (row, channel) pairs compared; largest σ {scale:?}");
    assert!(checked >= 6 * 55, "{checked}");
}
