//! docs/model.md §12.1: the paper scheme's stability limits on the paper case.

mod common;

use approx::assert_relative_eq;
use drillsim::solvers::paper_limits;

#[test]
fn paper_case_limits_match_model_section_12_1() {
    let model = common::example_model("stick-slip-15.toml");
    let l = paper_limits(&model).unwrap();
    // For Rayleigh damping λ_max(M⁻¹C) = α + β ω_max², an identity between the two extremal
    // iterations; ω_max and λ_max(M⁻¹C) themselves are checked against a dense eigensolution below.
    let (a, b) = (model.matrices.alpha, model.matrices.beta);
    assert_relative_eq!(
        l.damping_rate_max,
        a + b * l.omega_max * l.omega_max,
        max_relative = 1e-8
    );
    // docs/model.md: 2/λ_max(M⁻¹C) = 2.589e-4 s in the paper case; Δt = 2e-4 s is 77 % of it.
    assert_relative_eq!(l.dt_velocity, 2.589e-4, max_relative = 5e-4);
    assert_relative_eq!(l.dt_displacement, 2.0 / l.omega_max, max_relative = 1e-15);
    assert_eq!(l.dt_max(), l.dt_velocity);
    assert!((2e-4 / l.dt_max() - 0.77).abs() < 0.01);
    assert!(l.suggested_dt() < l.dt_max() && l.suggested_dt() > 0.8 * l.dt_max());
}

/// `λ_max` of the pencil `(A, M)` by a dense computation written here, apart from the library's
/// extremal iteration: `M = Q Λ Qᵀ`, `M^{-1/2} = Q Λ^{-1/2} Qᵀ`, and the largest eigenvalue of the
/// symmetric `M^{-1/2} A M^{-1/2}`.
fn dense_lambda_max(a: &drillsim::linalg::CsrMatrix, m: &drillsim::linalg::CsrMatrix) -> f64 {
    use faer::{Mat, Side};
    let n = m.n();
    let dense = |x: &drillsim::linalg::CsrMatrix| {
        let mut d = Mat::<f64>::zeros(n, n);
        for (i, j, v) in x.entries() {
            d[(i, j)] += v;
        }
        d
    };
    let (a, m) = (dense(a), dense(m));
    let evd = m.self_adjoint_eigen(Side::Lower).unwrap();
    let (q, lam) = (evd.U(), evd.S());
    assert!((0..n).all(|i| lam[i] > 0.0), "M is positive definite");
    let m_half_inv = Mat::<f64>::from_fn(n, n, |i, j| {
        (0..n).map(|k| q[(i, k)] * q[(j, k)] / lam[k].sqrt()).sum()
    });
    let s = &m_half_inv * &a * &m_half_inv;
    let s = Mat::<f64>::from_fn(n, n, |i, j| 0.5 * (s[(i, j)] + s[(j, i)]));
    let values = s.self_adjoint_eigenvalues(Side::Lower).unwrap();
    values.into_iter().fold(f64::NEG_INFINITY, f64::max)
}

#[test]
fn every_limit_matches_a_dense_eigensolution_and_central_takes_the_contacts() {
    use drillsim::case::IntegratorKind;
    use drillsim::linalg::TripletBuilder;
    // docs/model.md §12: the paper scheme's two limits from K and C, `central`'s from K with the
    // stiffest contacts engaged (the rock spring on the bit's u, the wall spring on every lateral
    // translation).
    let model = common::example_model("stick-slip-15.toml");
    let (k, m, c) = (
        &model.matrices.stiffness,
        &model.matrices.mass,
        &model.matrices.damping,
    );
    let mut kc = TripletBuilder::new(k.n());
    for (i, j, v) in k.entries() {
        kc.add(i, j, v);
    }
    kc.add(model.dofs.bit_u, model.dofs.bit_u, model.rock.stiffness);
    assert!(!model.lateral_nodes.is_empty());
    for node in &model.lateral_nodes {
        kc.add(node.v, node.v, model.wall.stiffness);
        kc.add(node.w, node.w, model.wall.stiffness);
    }
    let kc = kc.build();
    let omega_max = dense_lambda_max(k, m).sqrt();
    let omega_contact = dense_lambda_max(&kc, m).sqrt();
    let damping_rate = dense_lambda_max(c, m);
    assert!(omega_contact > omega_max, "the contacts stiffen the string");

    let central = drillsim::solvers::limits(&model, IntegratorKind::Central).unwrap();
    assert_relative_eq!(central.dt_contact, 2.0 / omega_contact, max_relative = 1e-8);
    assert_relative_eq!(
        central.dt_displacement,
        2.0 / omega_max,
        max_relative = 1e-8
    );
    assert_relative_eq!(central.dt_velocity, 2.0 / damping_rate, max_relative = 1e-8);
    assert_eq!(central.dt_max(), central.dt_contact);
    assert!(central.suggested_dt() < central.dt_contact);
    assert!(central.suggested_dt() >= 0.8 * central.dt_contact);

    let paper = paper_limits(&model).unwrap();
    assert_relative_eq!(
        paper.dt_max(),
        (2.0 / omega_max).min(2.0 / damping_rate),
        max_relative = 1e-8
    );
}
