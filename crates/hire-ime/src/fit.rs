//! Fitting manifold parameters from data with `faer` (SVD and least squares).
//!
//! | fit | input | output |
//! |---|---|---|
//! | [`fit_plane`] | probe contact points (m, world) | point on the plane + unit normal |
//! | [`fit_insertion_axis`] | approach + seating TCP positions (m, world) | axis origin, direction, depth |
//! | [`fit_rotation`] | TCP positions along a turning contact (m, world) | pivot, axis, radius, sweep |
//!
//! Each fit reports its RMS residual and fails with [`Error::TooFewSamples`] or
//! [`Error::Degenerate`] on input that does not determine the geometry (coincident or collinear
//! points, no motion), never with a panic.
//!
//! ```
//! use hire_ime::fit::fit_plane;
//! use nalgebra::Vector3;
//! let pts: Vec<_> = (0..20).map(|i| {
//!     let (x, y) = ((i % 5) as f64 * 0.01, (i / 5) as f64 * 0.01);
//!     Vector3::new(x, y, 0.1 + 0.2 * x) // a plane tilted about y
//! }).collect();
//! let fit = fit_plane(&pts, Some(Vector3::z())).unwrap();
//! let n = Vector3::new(-0.2, 0.0, 1.0).normalize();
//! assert!((fit.normal - n).norm() < 1e-9);
//! ```

use crate::geometry::{finite3, unit};
use crate::{Error, Result};
use faer::linalg::solvers::SolveLstsq;
use faer::Mat;
use nalgebra::{Matrix3, Vector3};

/// Smallest ratio of the second to the first principal spread for points to count as spanning
/// a plane (below it they are collinear).
pub const MIN_PLANAR_ASPECT: f64 = 0.02;

/// A fitted plane.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneFit {
    /// A point on the plane: the centroid of the samples (m, world).
    pub point: Vector3<f64>,
    /// Unit normal (world); oriented along the hint when one was given.
    pub normal: Vector3<f64>,
    /// RMS distance of the samples from the plane (m).
    pub rms: f64,
}

/// A fitted insertion axis.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisFit {
    /// Where the axis starts (m, world): the end of the approach (or the first seating sample)
    /// projected onto the fitted line.
    pub origin: Vector3<f64>,
    /// Unit insertion direction (world), pointing the way the seating moved.
    pub direction: Vector3<f64>,
    /// Depth reached along the axis from `origin` by the last seating sample (m).
    pub depth: f64,
    /// RMS lateral distance of the seating samples from the axis (m).
    pub rms: f64,
}

/// A fitted rotation: a circle in a plane.
#[derive(Debug, Clone, PartialEq)]
pub struct CircleFit {
    /// Circle centre = the pivot, on the plane of the samples (m, world).
    pub pivot: Vector3<f64>,
    /// Unit plane normal = rotation axis (world); oriented along the hint when given, else so
    /// that the motion turns positively (right-handed) about it.
    pub axis: Vector3<f64>,
    /// Radius (m).
    pub radius: f64,
    /// Signed angle swept from the first to the last sample about `axis` (rad).
    pub sweep: f64,
    /// RMS radial residual of the samples, in-plane (m).
    pub rms: f64,
    /// RMS distance of the samples from the fitted plane (m).
    pub plane_rms: f64,
}

struct Pca {
    centroid: Vector3<f64>,
    /// Singular values of the centred samples, descending.
    s: [f64; 3],
    /// Principal directions (columns of V), matching `s`.
    dirs: [Vector3<f64>; 3],
}

fn pca(what: &'static str, points: &[Vector3<f64>], need: usize) -> Result<Pca> {
    if points.len() < need {
        return Err(Error::TooFewSamples {
            what,
            got: points.len(),
            need,
        });
    }
    if let Some(i) = points.iter().position(|p| !finite3(p)) {
        return Err(Error::Numerical {
            what,
            detail: format!("sample {i} is not finite"),
        });
    }
    let n = points.len() as f64;
    let centroid = points.iter().sum::<Vector3<f64>>() / n;
    let m = Mat::<f64>::from_fn(points.len(), 3, |i, j| points[i][j] - centroid[j]);
    let svd = m.thin_svd().map_err(|e| Error::Numerical {
        what,
        detail: format!("SVD did not converge: {e:?}"),
    })?;
    let sv = svd.S().column_vector();
    let v = svd.V();
    let dir = |j: usize| Vector3::new(v[(0, j)], v[(1, j)], v[(2, j)]);
    let pca = Pca {
        centroid,
        s: [sv[0], sv[1], sv[2]],
        dirs: [dir(0), dir(1), dir(2)],
    };
    if pca.s[0].is_nan() || pca.s[0] <= 1e-12 {
        return Err(Error::degenerate(what, "all samples coincide"));
    }
    Ok(pca)
}

/// Fit a plane to probe contact points by SVD: the normal is the direction of least spread.
///
/// Needs at least 3 points that are not collinear (second principal spread at least
/// [`MIN_PLANAR_ASPECT`] of the first). `normal_hint` orients the normal (`normal · hint > 0`),
/// e.g. the outward direction the contact force pointed.
pub fn fit_plane(points: &[Vector3<f64>], normal_hint: Option<Vector3<f64>>) -> Result<PlaneFit> {
    const WHAT: &str = "plane fit";
    let p = pca(WHAT, points, 3)?;
    if p.s[1] < MIN_PLANAR_ASPECT * p.s[0] {
        return Err(Error::degenerate(
            WHAT,
            format!(
                "the points are collinear (spread across the line is {:.3} % of the spread along \
                 it): probe at least three points that are not on one line",
                100.0 * p.s[1] / p.s[0]
            ),
        ));
    }
    let mut normal = p.dirs[2];
    if let Some(h) = normal_hint {
        if normal.dot(&h) < 0.0 {
            normal = -normal;
        }
    }
    Ok(PlaneFit {
        point: p.centroid,
        normal,
        rms: p.s[2] / (points.len() as f64).sqrt(),
    })
}

/// Fit an insertion axis: a line through the seating samples by SVD (principal direction),
/// oriented the way the seating moved; the origin is the end of the approach projected onto
/// the line (the first seating sample when `approach` is empty).
///
/// Needs at least 3 seating samples that travel at least 0.1 mm.
pub fn fit_insertion_axis(approach: &[Vector3<f64>], seating: &[Vector3<f64>]) -> Result<AxisFit> {
    const WHAT: &str = "insertion axis fit";
    let p = pca(WHAT, seating, 3)?;
    if let Some(i) = approach.iter().position(|q| !finite3(q)) {
        return Err(Error::Numerical {
            what: WHAT,
            detail: format!("approach sample {i} is not finite"),
        });
    }
    let mut d = p.dirs[0];
    let first = seating[0];
    let last = seating[seating.len() - 1];
    let travel = (last - first).dot(&d);
    if travel.abs() < 1e-4 {
        return Err(Error::degenerate(
            WHAT,
            format!(
                "the seating moved {:.3} mm along its principal direction: need at least 0.1 mm",
                travel.abs() * 1e3
            ),
        ));
    }
    if travel < 0.0 {
        d = -d;
    }
    let start = approach.last().copied().unwrap_or(first);
    let origin = p.centroid + d * (start - p.centroid).dot(&d);
    let depth = (last - origin).dot(&d);
    let n = seating.len() as f64;
    Ok(AxisFit {
        origin,
        direction: d,
        depth,
        rms: ((p.s[1] * p.s[1] + p.s[2] * p.s[2]) / n).sqrt(),
    })
}

/// Fit a rotation from positions on a circular contact path: plane by SVD (its normal is the
/// axis), then the circle in that plane by an algebraic least-squares fit (Kåsa, solved by QR)
/// refined by Gauss–Newton on the geometric distances.
///
/// Needs at least 5 samples that are not collinear and bend enough to fix a radius (radius at
/// most 50× the spread of the samples). `axis_hint` orients the axis; without it the axis is
/// oriented so that the path turns positively about it.
pub fn fit_rotation(points: &[Vector3<f64>], axis_hint: Option<Vector3<f64>>) -> Result<CircleFit> {
    const WHAT: &str = "rotation fit";
    let p = pca(WHAT, points, 5)?;
    if p.s[1] < MIN_PLANAR_ASPECT * p.s[0] {
        return Err(Error::degenerate(
            WHAT,
            "the points are collinear: a rotation needs a curved contact path",
        ));
    }
    let n_pts = points.len();
    let (e1, e2, mut axis) = (p.dirs[0], p.dirs[1], p.dirs[2]);
    let uv: Vec<(f64, f64)> = points
        .iter()
        .map(|q| {
            let d = q - p.centroid;
            (d.dot(&e1), d.dot(&e2))
        })
        .collect();
    // Kåsa: u² + v² + D u + E v + F = 0 in the least-squares sense.
    let a = Mat::<f64>::from_fn(n_pts, 3, |i, j| match j {
        0 => uv[i].0,
        1 => uv[i].1,
        _ => 1.0,
    });
    let rhs = Mat::<f64>::from_fn(n_pts, 1, |i, _| -(uv[i].0 * uv[i].0 + uv[i].1 * uv[i].1));
    let sol = a.qr().solve_lstsq(&rhs);
    let (dd, ee, ff) = (sol[(0, 0)], sol[(1, 0)], sol[(2, 0)]);
    let (mut cu, mut cv) = (-dd / 2.0, -ee / 2.0);
    let r2 = cu * cu + cv * cv - ff;
    if !(r2.is_finite() && r2 > 0.0) {
        return Err(Error::degenerate(WHAT, "no circle fits the samples"));
    }
    let mut r = r2.sqrt();
    // Gauss–Newton on the geometric residuals d_i - r.
    for _ in 0..30 {
        let mut jtj = Matrix3::<f64>::zeros();
        let mut jtr = Vector3::<f64>::zeros();
        for &(u, v) in &uv {
            let (du, dv) = (u - cu, v - cv);
            let d = (du * du + dv * dv).sqrt().max(1e-12);
            let j = Vector3::new(-du / d, -dv / d, -1.0);
            let res = d - r;
            jtj += j * j.transpose();
            jtr += j * res;
        }
        let Some(step) = jtj.lu().solve(&(-jtr)) else {
            break;
        };
        if !finite3(&step) {
            break;
        }
        cu += step[0];
        cv += step[1];
        r += step[2];
        if step.norm() < 1e-13 {
            break;
        }
    }
    let spread = uv
        .iter()
        .map(|(u, v)| (u * u + v * v).sqrt())
        .fold(0.0, f64::max);
    if !(r.is_finite() && r > 0.0) || r > 50.0 * spread {
        return Err(Error::degenerate(
            WHAT,
            format!(
                "the path is nearly straight (radius {:.3} m over a spread of {:.4} m): the pivot \
                 is not determined",
                r, spread
            ),
        ));
    }
    let pivot = p.centroid + e1 * cu + e2 * cv;
    // Signed sweep about the current axis, unwrapped along the path.
    let sweep_about = |axis: &Vector3<f64>| {
        let (b1, b2) = (e1, axis.cross(&e1));
        let ang = |q: &Vector3<f64>| {
            let d = q - pivot;
            d.dot(&b2).atan2(d.dot(&b1))
        };
        let mut total = 0.0;
        let mut prev = ang(&points[0]);
        for q in &points[1..] {
            let a = ang(q);
            let mut da = a - prev;
            while da > std::f64::consts::PI {
                da -= 2.0 * std::f64::consts::PI;
            }
            while da < -std::f64::consts::PI {
                da += 2.0 * std::f64::consts::PI;
            }
            total += da;
            prev = a;
        }
        total
    };
    let mut sweep = sweep_about(&axis);
    let flip = match axis_hint.as_ref().and_then(unit) {
        Some(h) => axis.dot(&h) < 0.0,
        None => sweep < 0.0,
    };
    if flip {
        axis = -axis;
        sweep = -sweep;
    }
    let rms = (uv
        .iter()
        .map(|(u, v)| {
            let d = ((u - cu).powi(2) + (v - cv).powi(2)).sqrt() - r;
            d * d
        })
        .sum::<f64>()
        / n_pts as f64)
        .sqrt();
    Ok(CircleFit {
        pivot,
        axis,
        radius: r,
        sweep,
        rms,
        plane_rms: p.s[2] / (n_pts as f64).sqrt(),
    })
}
