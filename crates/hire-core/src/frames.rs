//! Frames, poses, wrenches and twists. SI units: m, rad, s, N, N·m.
//!
//! Vectors of six follow `[x, y, z, rx, ry, rz]`: for a [`Wrench`] `[fx, fy, fz, mx, my, mz]`
//! (N, N·m), for a [`Twist`] `[vx, vy, vz, wx, wy, wz]` (m/s, rad/s). Every wrench and twist
//! carries the [`Frame`] it is expressed in; a wrench is taken about the origin of its frame.
//!
//! ```
//! use hire_core::{Frame, Wrench};
//! use nalgebra::{Isometry3, Vector3};
//! // 3 N pushing along the TCP z axis, the TCP being 0.1 m above the world origin, rotated
//! // 180° about x (tool pointing down).
//! let world_from_tcp = Isometry3::new(Vector3::new(0.0, 0.0, 0.1), Vector3::new(std::f64::consts::PI, 0.0, 0.0));
//! let w_tcp = Wrench::new(Frame::Tcp, Vector3::new(0.0, 0.0, 3.0), Vector3::zeros());
//! let w_world = w_tcp.transformed(&world_from_tcp, Frame::World);
//! assert!((w_world.force().z + 3.0).abs() < 1e-12);
//! let back = w_world.transformed(&world_from_tcp.inverse(), Frame::Tcp);
//! assert!((back.as_vector() - w_tcp.as_vector()).norm() < 1e-12);
//! ```

use nalgebra::{Isometry3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// A pose: `world ← tcp` unless a doc comment says otherwise (translation in m).
pub type Pose = Isometry3<f64>;

/// The frame a wrench, twist or selection vector is expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Frame {
    /// The tool-centre-point frame (the F/T sensor's frame after the tool transform).
    Tcp,
    /// The fixed world (robot base) frame.
    World,
    /// A manifold's task frame (see `InteractionManifold::task_frame`).
    Task,
}

macro_rules! six_vector {
    ($(#[$m:meta])* $name:ident, $lin:ident, $ang:ident) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        pub struct $name {
            /// The frame the six values are expressed in.
            pub frame: Frame,
            /// `[linear (3), angular (3)]`.
            pub v: Vector6<f64>,
        }

        impl $name {
            /// From linear and angular parts in `frame`.
            pub fn new(frame: Frame, $lin: Vector3<f64>, $ang: Vector3<f64>) -> Self {
                let mut v = Vector6::zeros();
                v.fixed_rows_mut::<3>(0).copy_from(&$lin);
                v.fixed_rows_mut::<3>(3).copy_from(&$ang);
                Self { frame, v }
            }

            /// All zeros in `frame`.
            pub fn zero(frame: Frame) -> Self {
                Self { frame, v: Vector6::zeros() }
            }

            /// From a six-vector in `frame`.
            pub fn from_vector(frame: Frame, v: Vector6<f64>) -> Self {
                Self { frame, v }
            }

            /// The six values.
            pub fn as_vector(&self) -> &Vector6<f64> {
                &self.v
            }

            /// The linear part.
            pub fn $lin(&self) -> Vector3<f64> {
                self.v.fixed_rows::<3>(0).into_owned()
            }

            /// The angular part.
            pub fn $ang(&self) -> Vector3<f64> {
                self.v.fixed_rows::<3>(3).into_owned()
            }

            /// Whether all six values are finite.
            pub fn is_finite(&self) -> bool {
                self.v.iter().all(|x| x.is_finite())
            }
        }
    };
}

six_vector!(
    /// A wrench: force (N) and moment (N·m) about the origin of `frame`.
    Wrench, force, moment
);
six_vector!(
    /// A twist: linear velocity (m/s) of the origin of `frame` and angular velocity (rad/s),
    /// both expressed in `frame`.
    Twist, linear, angular
);

impl Wrench {
    /// Express this wrench in another frame.
    ///
    /// `new_from_self` is the pose of this wrench's frame in the new frame
    /// (`p_new = new_from_self * p_self`). The moment is re-taken about the new origin:
    /// `f' = R f`, `m' = R m + t × f'`.
    pub fn transformed(&self, new_from_self: &Isometry3<f64>, new_frame: Frame) -> Wrench {
        let r = new_from_self.rotation;
        let t = new_from_self.translation.vector;
        let f = r * self.force();
        let m = r * self.moment() + t.cross(&f);
        Wrench::new(new_frame, f, m)
    }

    /// The norm of the force part (N).
    pub fn force_norm(&self) -> f64 {
        self.v.fixed_rows::<3>(0).norm()
    }
}

impl Twist {
    /// Express this twist in another frame, keeping the same reference point (the origin of
    /// this twist's frame): both parts are rotated, `v' = R v`, `w' = R w`.
    pub fn rotated(&self, new_from_self: &Isometry3<f64>, new_frame: Frame) -> Twist {
        let r = new_from_self.rotation;
        Twist::new(new_frame, r * self.linear(), r * self.angular())
    }
}

/// Per-axis force/motion selection in some task frame: `true` = wrench-regulated axis.
pub type Selection = [bool; 6];
