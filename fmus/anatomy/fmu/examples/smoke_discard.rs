//! A step recorded in the system smoke scenario (`smoke_fc_ob`, trial 0, step 0): with the
//! membrane inputs the master fed in (recorded from the FMPy master) and body offset
//! rz = -2.2 deg, tx = -2.2 mm, ty = +4.4 mm. With the tangent-line springs and the
//! Gauss-Newton solve the Anatomy FMU discarded it (Levenberg-Marquardt stalled at a residual
//! of 0.61); with the power-law springs and the minimisation it finds the equilibrium (also a
//! test, `recorded_discard_of_the_smoke_scenario_now_finds_the_equilibrium`). The monolithic
//! model at the reference input converges from the placed head (stable, margin 49) and from
//! q = 0 to a saddle (margin -6.4): the point-contact potential has several stationary points.
//! `cargo run --release -p anatomy-fmu --example smoke_discard`.

#![allow(clippy::field_reassign_with_default)] // recorded values, set one by one

use anatomy_fmu::*;
use fmu_runtime::Model;
fn main() {
    monolithic();
    let mut v = AnatomyVars::default();
    v.body_offset_rz = -0.038122644171235835;
    v.body_offset_tx = -0.0021622111990394865;
    v.body_offset_ty = 0.004357380695415341;
    v.rois = 9;
    let mut f = AnatomyFmu::new(&v, None).unwrap();
    f.exit_initialization(&mut v).unwrap();
    println!("placed q {} {} {} {} {}", v.q_1, v.q_2, v.q_3, v.q_4, v.q_5);
    v.evaluated_compression_1 = 0.00716372807894456;
    v.evaluated_compression_2 = 0.007209811763680109;
    v.evaluated_compression_3 = 0.0072532749356852624;
    v.evaluated_compression_4 = 0.007568621030779148;
    v.evaluated_compression_5 = 0.007195761098856501;
    v.evaluated_compression_6 = 0.007480837032994889;
    v.evaluated_compression_7 = 0.00938540108844893;
    v.evaluated_compression_8 = 0.006909154259091013;
    v.force_1 = 18.12226505107054;
    v.force_2 = 18.61997938006948;
    v.force_3 = 19.10036217862202;
    v.force_4 = 22.917912422691746;
    v.force_5 = 18.466968280149082;
    v.force_6 = 21.795014643128773;
    v.force_7 = 116.08752685149365;
    v.force_8 = 19.00802192809621;
    v.free_deflection_1 = 0.016845805135439144;
    v.free_deflection_2 = 0.016845805135439148;
    v.free_deflection_3 = 0.016845805135439148;
    v.free_deflection_4 = 0.016845805135439144;
    v.free_deflection_5 = 0.016845805135439148;
    v.free_deflection_6 = 0.016845805135439162;
    v.free_deflection_7 = 0.017159113292622895;
    v.free_deflection_8 = 0.016977023415075496;
    v.sphere_curvature_1 = 1.0 / 0.05426487888118171;
    v.sphere_curvature_2 = 1.0 / 0.054264878881181706;
    v.sphere_curvature_3 = 1.0 / 0.054264878881181706;
    v.sphere_curvature_4 = 1.0 / 0.05426487888118171;
    v.sphere_curvature_5 = 1.0 / 0.054264878881181706;
    v.sphere_curvature_6 = 1.0 / 0.054264878881181665;
    v.sphere_curvature_7 = 1.0 / 0.10795998329884367;
    v.sphere_curvature_8 = 1.0 / 0.10893485959239262;
    v.stiffness_1 = 10671.610840746971;
    v.stiffness_2 = 10929.512761835054;
    v.stiffness_3 = 11176.297993865492;
    v.stiffness_4 = 13064.027010903572;
    v.stiffness_5 = 10850.45761541638;
    v.stiffness_6 = 12521.369335691064;
    v.stiffness_7 = 66821.69070331768;
    v.stiffness_8 = 17060.481872894256;
    let r = f.do_step(0.0, 1.0, &mut v);
    println!("{r:?} q {} {} {} {} {}", v.q_1, v.q_2, v.q_3, v.q_4, v.q_5);
}

fn monolithic() {
    let m = patient::Membranes::table_5_7(&patient::MembraneModel::Geometric).unwrap();
    let p = patient::Patient::new(m, Default::default()).unwrap();
    let r = p.reference().unwrap();
    let body = anatomy::Pose::new(
        0.0,
        0.0,
        -0.038122644171235835,
        -0.0021622111990394865,
        0.004357380695415341,
        0.0,
    );
    let cfg = p.configure(&body).unwrap();
    let s = p.solve(
        &cfg,
        &Default::default(),
        &r.input,
        &nalgebra::Vector3::zeros(),
    );
    match s {
        Ok(s) => println!(
            "monolithic at u0: q {:?} margin {}",
            s.equilibrium.q.as_slice(),
            s.equilibrium.stability_margin()
        ),
        Err(e) => println!("monolithic at u0: {e}"),
    }
    let s0 = p.solve_from(
        &cfg,
        &Default::default(),
        &r.input,
        &nalgebra::Vector3::zeros(),
        &Default::default(),
    );
    match s0 {
        Ok(s) => println!(
            "monolithic at u0 from q = 0: q {:?} margin {}",
            s.equilibrium.q.as_slice(),
            s.equilibrium.stability_margin()
        ),
        Err(e) => println!("monolithic at u0 from q = 0: {e}"),
    }
}
