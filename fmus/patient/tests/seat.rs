//! The neck length parameter (Eq. 7-40) and the seat: a patient whose neck differs from the
//! nominal one lies with his body shifted so that his own skull at `q = 0` is at the device
//! centre (docs/patient.md). Geometric membranes: no tables needed.

use anatomy::placement::device_centre;
use anatomy::{HeadNeck, Pose};
use controller::NominalModel;
use patient::model::NECK_LENGTH;
use patient::{MembraneModel, Membranes, Parameters, Patient};

fn patient(neck_length_scale: f64) -> Patient {
    Patient::new(
        Membranes::table_5_7(&MembraneModel::Geometric).unwrap(),
        Parameters {
            neck_length_scale,
            ..Parameters::default()
        },
    )
    .unwrap()
}

#[test]
fn the_nominal_patient_has_no_seat() {
    // Exactly zero: the same kinematics subtracted from itself, so the nominal patient's
    // results do not change by a bit.
    assert_eq!(patient(1.0).seat, nalgebra::Vector3::zeros());
}

#[test]
fn a_ten_percent_longer_neck_moves_the_head_cog_by_ten_percent_of_0_194_m() {
    // Eq. (7-40): the neck length (C7 to the head's CoG, 0.194 m) grows by 10 %. The head is
    // rigid on the condyle, so its CoG at q = 0 moves by 0.1 * 0.194 m along CC (y), nothing
    // else (analytic: the scale changes the CC lengths only).
    let p = Parameters {
        neck_length_scale: 1.1,
        ..Parameters::default()
    };
    let d = p.head_neck().cog_reference() - HeadNeck::thesis().cog_reference();
    eprintln!("CoG moved by {:?} m", d.as_slice());
    assert!((d.y - 0.1 * NECK_LENGTH).abs() < 1e-15, "{d:?}");
    assert!(d.x.abs() < 1e-15 && d.z.abs() < 1e-15, "{d:?}");
    assert!((p.neck_length() - 1.1 * NECK_LENGTH).abs() < 1e-15);
}

#[test]
fn the_seat_brings_the_own_skull_at_rest_to_the_device_centre() {
    let p = patient(1.1);
    // The body goes 19.4 mm towards the feet (-y), the head stays where the nominal one is.
    eprintln!("seat {:?} m", p.seat.as_slice());
    assert!((p.seat.y + 0.1 * NECK_LENGTH).abs() < 1e-15, "{:?}", p.seat);
    assert!(p.seat.x.abs() < 1e-15 && p.seat.z.abs() < 1e-15);
    // Without a body offset the placement (Eq. 6-20) needs no neck motion at all: its
    // optimum is q = 0 (cost 0), as for the nominal patient.
    let cfg = p.configure(&Pose::zeros()).unwrap();
    eprintln!("placed q = {:?}", cfg.placed.as_slice());
    assert!(cfg.placed.norm() < 1e-12, "{:?}", cfg.placed);
    // So the contacts are the nominal patient's ones up to the head mesh's own change: the
    // same actuators touch the same link.
    let nominal = patient(1.0).configure(&Pose::zeros()).unwrap();
    for (a, b) in cfg.contacts.iter().zip(nominal.contacts.iter()) {
        assert_eq!(a.geometry.link, b.geometry.link);
    }
}

#[test]
fn room_frame_outputs_carry_the_seat() {
    // Eq. (7-3) with the seated body: at zero couch and body offset and q = 0 the skull ROI
    // is at the device centre for both patients (to round-off), the body ROI of the longer
    // neck at the seat.
    let (long, nominal) = (patient(1.1), patient(1.0));
    let x = controller::state(&Pose::zeros(), &Pose::zeros(), &nalgebra::Vector5::zeros());
    let u = controller::input(&Pose::zeros(), &controller::Pistons::from_element(0.5));
    let (yl, yn) = (long.output(&x, &u), nominal.output(&x, &u));
    let rois = long.rois().to_vec();
    let centre = device_centre(&HeadNeck::thesis());
    for (i, r) in rois.iter().enumerate() {
        let (pl, pn) = (yl.rows(6 * i, 6), yn.rows(6 * i, 6));
        match r {
            controller::Roi::Skull => {
                assert!((pl - pn).norm() < 1e-15, "{r:?}: {pl} vs {pn}");
                assert!((pn - centre).norm() < 1e-15);
            }
            controller::Roi::Body => {
                let d = pl - pn;
                assert!((d.fixed_rows::<3>(3) - long.seat).norm() < 1e-15, "{d}");
                assert!(d.fixed_rows::<3>(0).norm() == 0.0);
            }
            _ => {}
        }
    }
    // And the output Jacobian is still the derivative of the output (central differences).
    let c = long.output_jacobian(&x, &u);
    let h = 1e-6;
    for j in 0..controller::STATE_DIM {
        let (mut xp, mut xm) = (x, x);
        xp[j] += h;
        xm[j] -= h;
        let fd = (long.output(&xp, &u) - long.output(&xm, &u)) / (2.0 * h);
        let err = (fd - c.column(j)).amax();
        assert!(err < 1e-8, "column {j}: {err}");
    }
}
