use hire_core::{Frame, Twist, Wrench};
use nalgebra::{Isometry3, Vector3};
use proptest::prelude::*;

fn iso() -> impl Strategy<Value = Isometry3<f64>> {
    (
        prop::array::uniform3(-2.0f64..2.0),
        prop::array::uniform3(-3.0f64..3.0),
    )
        .prop_map(|(t, r)| Isometry3::new(Vector3::from(t), Vector3::from(r)))
}

fn vec3() -> impl Strategy<Value = Vector3<f64>> {
    prop::array::uniform3(-50.0f64..50.0).prop_map(Vector3::from)
}

proptest! {
    /// A wrench moved to another frame and back equals itself.
    #[test]
    fn wrench_round_trip(t in iso(), f in vec3(), m in vec3()) {
        let w = Wrench::new(Frame::Tcp, f, m);
        let back = w.transformed(&t, Frame::World).transformed(&t.inverse(), Frame::Tcp);
        prop_assert!((back.v - w.v).norm() < 1e-9 * (1.0 + w.v.norm()));
        prop_assert_eq!(back.frame, Frame::Tcp);
    }

    /// Transforming through two frames equals transforming by their composition.
    #[test]
    fn wrench_composition(a in iso(), b in iso(), f in vec3(), m in vec3()) {
        let w = Wrench::new(Frame::Tcp, f, m);
        let two = w.transformed(&b, Frame::Task).transformed(&a, Frame::World);
        let one = w.transformed(&(a * b), Frame::World);
        prop_assert!((two.v - one.v).norm() < 1e-9 * (1.0 + w.v.norm()));
    }

    /// The power a wrench does on a twist does not depend on the frame both are expressed in.
    #[test]
    fn power_is_frame_invariant(t in iso(), f in vec3(), m in vec3(), v in vec3(), om in vec3()) {
        // Twist of the TCP frame origin, in TCP coordinates.
        let tw = Twist::new(Frame::Tcp, v, om);
        let w = Wrench::new(Frame::Tcp, f, m);
        let p_tcp = f.dot(&v) + m.dot(&om);
        // Express both at the world origin: v_o = R v + ω' × (-p) ... use the adjoint.
        let r = t.rotation;
        let p = t.translation.vector;
        let om_w = r * om;
        let v_w = r * v - om_w.cross(&p); // velocity of the point at the world origin
        let ww = w.transformed(&t, Frame::World);
        let p_world = ww.force().dot(&v_w) + ww.moment().dot(&om_w);
        prop_assert!((p_tcp - p_world).abs() < 1e-7 * (1.0 + p_tcp.abs()));
        prop_assert!((tw.rotated(&t, Frame::World).angular() - om_w).norm() < 1e-12);
    }
}

#[test]
fn a_pure_force_off_axis_creates_the_expected_moment() {
    // 1 N along world x applied at the TCP, TCP 0.5 m above the world origin.
    let t = Isometry3::translation(0.0, 0.0, 0.5);
    let w = Wrench::new(Frame::Tcp, Vector3::x(), Vector3::zeros()).transformed(&t, Frame::World);
    assert!((w.moment() - Vector3::new(0.0, 0.5, 0.0)).norm() < 1e-12);
    assert!((w.force_norm() - 1.0).abs() < 1e-12);
}
