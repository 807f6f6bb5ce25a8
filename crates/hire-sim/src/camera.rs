//! Ray-cast cameras: per pixel one ray through the rapier query pipeline.
//!
//! Output: an [`Image`] `height × width × 2`, channel 0 = z-depth along the optical axis (m,
//! `far` on a miss), channel 1 = intensity/silhouette in [0, 1] (Lambertian shading of the
//! surface albedo). Transparent surfaces do not stop the depth ray — it continues to what lies
//! behind, with a fixed per-pixel refraction error (deterministic, so one scene state always
//! renders the same image) — but they do leave a rim-lit silhouette in the intensity channel.
//!
//! Camera frame: optical axis +z, image x to the right, image y down (OpenCV convention).
//!
//! Cylinders are intersected exactly ([`ray_cylinder`]): parry casts rays on them by GJK,
//! whose time of impact and normal carry an error that depends on the ray in the cylinder's
//! own frame, so a cylinder turned about its axis rendered differently at its rim and cap
//! (a quarter-turned latch handle could be told from the unturned one by its hub's pixels).

use crate::config::CameraConfig;
use ::nalgebra::{Isometry3, Vector3};
use hire_core::Image;
use rapier3d::prelude::*;

/// Bits of a collider's `user_data` read by the renderer.
pub mod material {
    /// Albedo in [0, 1], stored as `albedo · 255` in bits 0..8.
    pub fn encode(albedo: f64, transparent: bool) -> u128 {
        let a = (albedo.clamp(0.0, 1.0) * 255.0).round() as u128;
        a | if transparent { 1 << 8 } else { 0 }
    }
    /// Invisible to cameras (helper geometry).
    pub const HIDDEN: u128 = 1 << 9;
    /// Albedo of an encoded material.
    pub fn albedo(u: u128) -> f32 {
        (u & 0xff) as f32 / 255.0
    }
    /// Whether the material is transparent.
    pub fn transparent(u: u128) -> bool {
        u & (1 << 8) != 0
    }
    /// Whether the collider is hidden.
    pub fn hidden(u: u128) -> bool {
        u & HIDDEN != 0
    }
}

fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A roughly standard-normal value that depends only on `key`.
fn hash_normal(key: u64) -> f32 {
    let mut s = 0.0f32;
    let mut k = key;
    for _ in 0..4 {
        k = splitmix(k);
        s += (k >> 40) as f32 / (1u64 << 24) as f32;
    }
    (s - 2.0) * 1.732
}

/// The first intersection of the ray `o + t·d` (`t >= 0`) with a solid cylinder of radius `r`
/// and half height `h` about the local y axis (parry's [`Cylinder`]), in the cylinder's frame:
/// `(t, outward unit normal)`. `None` on a miss, or from inside the cylinder.
pub fn ray_cylinder(
    o: &Vector3<f64>,
    d: &Vector3<f64>,
    r: f64,
    h: f64,
) -> Option<(f64, Vector3<f64>)> {
    if o.x * o.x + o.z * o.z <= r * r && o.y.abs() <= h {
        return None;
    }
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let mut keep = |t: f64, n: Vector3<f64>| {
        if t >= 0.0 && best.is_none_or(|(bt, _)| t < bt) {
            best = Some((t, n));
        }
    };
    let a = d.x * d.x + d.z * d.z;
    if a > 0.0 {
        let b = o.x * d.x + o.z * d.z;
        let c = o.x * o.x + o.z * o.z - r * r;
        let disc = b * b - a * c;
        if disc >= 0.0 {
            // The entry root: the ray starts outside, so the smaller root is where it enters.
            let t = (-b - disc.sqrt()) / a;
            let p = o + d * t;
            if p.y.abs() <= h {
                keep(t, Vector3::new(p.x, 0.0, p.z) / r);
            }
        }
    }
    if d.y != 0.0 {
        for cap in [h, -h] {
            let t = (cap - o.y) / d.y;
            let p = o + d * t;
            if p.x * p.x + p.z * p.z <= r * r {
                keep(t, Vector3::new(0.0, cap.signum(), 0.0));
            }
        }
    }
    best
}

/// A cylinder collider in f64, intersected by [`ray_cylinder`] instead of parry's GJK.
struct ExactCylinder {
    handle: ColliderHandle,
    pose: Isometry3<f64>,
    radius: f64,
    half_height: f64,
    user_data: u128,
}

/// The nearest surface a ray meets: `(collider, distance along the ray (m), world normal,
/// material)`.
type Hit = (ColliderHandle, f32, Vector, u128);

/// The first hit of the ray from `origin` along the unit `dir` within `max_toi`: parry's query
/// over every collider but cylinders (`q`, whose filter leaves them out), then each cylinder
/// in `cylinders` exactly; the nearer wins.
fn first_hit(
    world: &PhysicsWorld,
    q: &QueryPipeline<'_>,
    cylinders: &[&ExactCylinder],
    origin: &Vector3<f64>,
    dir: &Vector3<f64>,
    max_toi: f32,
) -> Option<Hit> {
    let ray = Ray::new(crate::convert::v_to_g(origin), crate::convert::v_to_g(dir));
    let mut best = q
        .cast_ray_and_get_normal(&ray, max_toi, true)
        .map(|(h, hit)| {
            let ud = world.colliders.get(h).map(|c| c.user_data).unwrap_or(0);
            (h, hit.time_of_impact, hit.normal, ud)
        });
    for c in cylinders {
        let o = c.pose.inverse_transform_point(&(*origin).into()).coords;
        let d = c.pose.inverse_transform_vector(dir);
        if let Some((t, n)) = ray_cylinder(&o, &d, c.radius, c.half_height) {
            let t = t as f32;
            if t <= max_toi && best.is_none_or(|(_, bt, _, _)| t < bt) {
                let n = crate::convert::v_to_g(&(c.pose.rotation * n));
                best = Some((c.handle, t, n, c.user_data));
            }
        }
    }
    best
}

/// Render one view from `world_from_cam` (camera axes as documented in the module).
pub fn render(
    world: &PhysicsWorld,
    name: &str,
    world_from_cam: &Isometry3<f64>,
    cfg: &CameraConfig,
    exclude: &[ColliderHandle],
    view_key: u64,
) -> Image {
    let (w, h) = (cfg.width, cfg.height);
    let mut img = Image::zeros(name, w, h, 2);
    let f = (h as f64 / 2.0) / (cfg.fov_deg.to_radians() / 2.0).tan();
    let origin = world_from_cam.translation.vector;
    let far = cfg.far as f32;
    let light = Vector::new(0.3, -0.2, 1.0).normalize();
    let visible = |hnd: ColliderHandle, c: &Collider| {
        !exclude.contains(&hnd) && !material::hidden(c.user_data)
    };
    let cylinders: Vec<ExactCylinder> = world
        .colliders
        .iter()
        .filter(|(hnd, c)| visible(*hnd, c))
        .filter_map(|(hnd, c)| {
            let cyl = c.shape().as_cylinder()?;
            Some(ExactCylinder {
                handle: hnd,
                pose: crate::convert::iso_from_g(c.position()),
                radius: cyl.radius as f64,
                half_height: cyl.half_height as f64,
                user_data: c.user_data,
            })
        })
        .collect();
    let all_cyl: Vec<&ExactCylinder> = cylinders.iter().collect();
    let opaque_cyl: Vec<&ExactCylinder> = cylinders
        .iter()
        .filter(|c| !material::transparent(c.user_data))
        .collect();
    let not_cylinder = |c: &Collider| c.shape().as_cylinder().is_none();
    let rest = |hnd: ColliderHandle, c: &Collider| visible(hnd, c) && not_cylinder(c);
    let rest_opaque =
        |hnd: ColliderHandle, c: &Collider| rest(hnd, c) && !material::transparent(c.user_data);
    let q_all = world.query_pipeline_with_filter(QueryFilter::default().predicate(&rest));
    let q_opaque = world.query_pipeline_with_filter(QueryFilter::default().predicate(&rest_opaque));
    for v in 0..h {
        for u in 0..w {
            let dc = Vector3::new(
                (u as f64 + 0.5 - w as f64 / 2.0) / f,
                (v as f64 + 0.5 - h as f64 / 2.0) / f,
                1.0,
            )
            .normalize();
            let dz = dc.z as f32;
            let dir64 = world_from_cam.rotation * dc;
            let dir = crate::convert::v_to_g(&dir64);
            let shade = |n: Vector, alb: f32| {
                alb * (0.25 + 0.75 * n.dot(light).abs().max(n.dot(-dir).max(0.0)).min(1.0))
            };
            let hit = first_hit(world, &q_all, &all_cyl, &origin, &dir64, far / dz);
            let (depth, inten) = match hit {
                None => (far, 0.0),
                Some((hnd, toi, normal, ud)) => {
                    if material::transparent(ud) {
                        let rim = 1.0 - normal.dot(-dir).abs();
                        let sil = 0.35 + 0.65 * rim;
                        let key = view_key
                            ^ ((u as u64) << 20)
                            ^ ((v as u64) << 40)
                            ^ hnd.into_raw_parts().0 as u64;
                        let noise = hash_normal(key) * cfg.transparent_depth_noise as f32;
                        let behind =
                            first_hit(world, &q_opaque, &opaque_cyl, &origin, &dir64, far / dz);
                        let (bd, bi) = match behind {
                            None => (far, 0.0),
                            Some((_, toi2, n2, ud2)) => {
                                (toi2 * dz, shade(n2, material::albedo(ud2)))
                            }
                        };
                        ((bd + noise).clamp(0.0, far), 0.5 * bi + 0.5 * sil)
                    } else {
                        (toi * dz, shade(normal, material::albedo(ud)))
                    }
                }
            };
            let k = (v * w + u) * 2;
            img.data[k] = depth;
            img.data[k + 1] = inten.clamp(0.0, 1.0);
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert::iso_to_g;
    use ::nalgebra::{Point3, UnitQuaternion};
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn ray_cylinder_hits_side_and_caps_where_worked_out_by_hand() {
        let (r, h) = (0.01, 0.02);
        // Along +z toward the axis: the side at z = −r, normal −z.
        let (t, n) = ray_cylinder(&Vector3::new(0.0, 0.0, -1.0), &Vector3::z(), r, h).unwrap();
        assert!((t - (1.0 - r)).abs() < 1e-12 && (n + Vector3::z()).norm() < 1e-12);
        // Straight down onto the top cap, off the axis.
        let (t, n) = ray_cylinder(&Vector3::new(0.005, 1.0, 0.0), &-Vector3::y(), r, h).unwrap();
        assert!((t - (1.0 - h)).abs() < 1e-12 && (n - Vector3::y()).norm() < 1e-12);
        // Up through the bottom cap.
        let (t, n) = ray_cylinder(&Vector3::new(0.0, -1.0, 0.0), &Vector3::y(), r, h).unwrap();
        assert!((t - (1.0 - h)).abs() < 1e-12 && (n + Vector3::y()).norm() < 1e-12);
        // A ray past the rim, one under the bottom cap, one from inside: misses.
        assert!(ray_cylinder(&Vector3::new(0.011, 1.0, 0.0), &-Vector3::y(), r, h).is_none());
        let under = Vector3::new(0.0, -0.03, -1.0);
        assert!(ray_cylinder(&under, &Vector3::z(), r, h).is_none());
        assert!(ray_cylinder(&Vector3::zeros(), &Vector3::z(), r, h).is_none());
        // Behind the ray: no hit.
        assert!(ray_cylinder(&Vector3::new(0.0, 0.0, 1.0), &Vector3::z(), r, h).is_none());
    }

    /// A cylinder standing on a plate (axis world z, as the latch's hub), yawed by `yaw` about
    /// its own axis, seen obliquely from above (`None`: the plate alone).
    fn render_hub(yaw: Option<f64>) -> Image {
        let mut world = PhysicsWorld::new();
        world.insert_collider(
            ColliderBuilder::cuboid(0.1, 0.1, 0.005)
                .translation(Vector::new(0.0, 0.0, -0.005))
                .user_data(material::encode(0.7, false)),
            None,
        );
        if let Some(yaw) = yaw {
            let pose = Isometry3::from_parts(
                Vector3::new(0.003, -0.002, 0.008).into(),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)
                    * UnitQuaternion::from_euler_angles(FRAC_PI_2, 0.0, 0.0),
            );
            world.insert_collider(
                ColliderBuilder::cylinder(0.008, 0.012)
                    .position(iso_to_g(&pose))
                    .user_data(material::encode(0.35, false)),
                None,
            );
        }
        world.step();
        let eye = Point3::new(-0.02, -0.05, 0.12);
        let cam = crate::sim::look_at(&eye, &Point3::origin(), &Vector3::z());
        render(&world, "wrist", &cam, &CameraConfig::default(), &[], 7)
    }

    #[test]
    fn a_cylinder_turned_about_its_axis_renders_the_same() {
        let base = render_hub(Some(0.0));
        let plate = render_hub(None);
        let on_hub = base
            .data
            .chunks(2)
            .zip(plate.data.chunks(2))
            .filter(|(a, b)| (a[0] - b[0]).abs() > 1e-3)
            .count();
        assert!(on_hub > 50, "the hub covers {on_hub} pixels");
        for yaw in [FRAC_PI_2, 0.3, -1.1, 2.0 * FRAC_PI_2] {
            let other = render_hub(Some(yaw));
            let worst = base
                .data
                .iter()
                .zip(&other.data)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-5, "yaw {yaw}: a pixel differs by {worst}");
        }
    }
}
