//! What a policy sees: camera [`Image`]s, robot state and the latest wrench, bundled in an
//! [`Observation`]; what a backend reports: [`RobotState`].

use crate::{Frame, Instant, Pose, Twist, Wrench};
use serde::{Deserialize, Serialize};

/// A camera image, row-major `height × width × channels`, `f32` values.
///
/// Channel meaning is set by the camera (hire-sim: `[depth (m), intensity/silhouette (0..1)]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Image {
    /// The view's name, e.g. `"global"` or `"wrist"`.
    pub name: String,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Channels per pixel.
    pub channels: usize,
    /// `height * width * channels` values, row-major, channels last.
    pub data: Vec<f32>,
}

impl Image {
    /// A zero-filled image.
    pub fn zeros(name: impl Into<String>, width: usize, height: usize, channels: usize) -> Self {
        Image {
            name: name.into(),
            width,
            height,
            channels,
            data: vec![0.0; width * height * channels],
        }
    }

    /// Whether `data` has the length the dimensions say.
    pub fn is_consistent(&self) -> bool {
        self.data.len() == self.width * self.height * self.channels
    }

    /// The value at pixel `(x, y)`, channel `c`, if inside the image.
    pub fn get(&self, x: usize, y: usize, c: usize) -> Option<f32> {
        (x < self.width && y < self.height && c < self.channels)
            .then(|| self.data[(y * self.width + x) * self.channels + c])
    }

    /// Mean absolute difference to another image of the same shape, over channel `c`
    /// (`None` if the shapes differ).
    pub fn mean_abs_diff(&self, other: &Image, c: usize) -> Option<f64> {
        if self.width != other.width
            || self.height != other.height
            || self.channels != other.channels
            || c >= self.channels
        {
            return None;
        }
        let n = self.width * self.height;
        let s: f64 = (0..n)
            .map(|i| {
                let k = i * self.channels + c;
                (self.data[k] - other.data[k]).abs() as f64
            })
            .sum();
        Some(s / n.max(1) as f64)
    }
}

/// The robot's measured state as a backend reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotState {
    /// Time of the measurement.
    pub t: Instant,
    /// TCP pose, world ← tcp (m).
    pub tcp_pose: Pose,
    /// TCP twist in [`Frame::World`] (m/s, rad/s).
    pub tcp_twist: Twist,
    /// External wrench at the TCP in [`Frame::Tcp`] (N, N·m), as sensed.
    pub wrench_tcp: Wrench,
    /// Gripper opening in [0, 1] (0 = closed).
    pub gripper: f64,
}

impl RobotState {
    /// A robot at rest at `pose` with no external load.
    pub fn at_rest(t: Instant, pose: Pose) -> Self {
        RobotState {
            t,
            tcp_pose: pose,
            tcp_twist: Twist::zero(Frame::World),
            wrench_tcp: Wrench::zero(Frame::Tcp),
            gripper: 1.0,
        }
    }

    /// Whether every number in the state is finite.
    pub fn is_finite(&self) -> bool {
        let p = &self.tcp_pose;
        p.translation.vector.iter().all(|x| x.is_finite())
            && p.rotation.coords.iter().all(|x| x.is_finite())
            && self.tcp_twist.is_finite()
            && self.wrench_tcp.is_finite()
            && self.gripper.is_finite()
    }
}

/// Everything a policy observes at one decision time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Decision time.
    pub t: Instant,
    /// Camera views (by name, e.g. `global`, `wrist`).
    pub views: Vec<Image>,
    /// The task instruction in natural language.
    pub instruction: String,
    /// TCP pose, world ← tcp.
    pub tcp_pose: Pose,
    /// TCP twist in [`Frame::World`].
    pub tcp_twist: Twist,
    /// Gripper opening in [0, 1].
    pub gripper: f64,
    /// The latest external wrench at the TCP in [`Frame::Tcp`].
    pub wrench: Wrench,
}

impl Observation {
    /// The view called `name`, if present.
    pub fn view(&self, name: &str) -> Option<&Image> {
        self.views.iter().find(|v| v.name == name)
    }
}
