//! Ray-cast cameras: per pixel one ray through the rapier query pipeline.
//!
//! Output: an [`Image`] `height × width × 2`, channel 0 = z-depth along the optical axis (m,
//! `far` on a miss), channel 1 = intensity/silhouette in [0, 1] (Lambertian shading of the
//! surface albedo). Transparent surfaces do not stop the depth ray — it continues to what lies
//! behind, with a fixed per-pixel refraction error (deterministic, so one scene state always
//! renders the same image) — but they do leave a rim-lit silhouette in the intensity channel.
//!
//! Camera frame: optical axis +z, image x to the right, image y down (OpenCV convention).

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
    let origin = crate::convert::v_to_g(&world_from_cam.translation.vector);
    let far = cfg.far as f32;
    let light = Vector::new(0.3, -0.2, 1.0).normalize();
    let opaque = |hnd: ColliderHandle, c: &Collider| {
        !exclude.contains(&hnd)
            && !material::hidden(c.user_data)
            && !material::transparent(c.user_data)
    };
    let visible = |hnd: ColliderHandle, c: &Collider| {
        !exclude.contains(&hnd) && !material::hidden(c.user_data)
    };
    let q_all = world.query_pipeline_with_filter(QueryFilter::default().predicate(&visible));
    let q_opaque = world.query_pipeline_with_filter(QueryFilter::default().predicate(&opaque));
    for v in 0..h {
        for u in 0..w {
            let dc = Vector3::new(
                (u as f64 + 0.5 - w as f64 / 2.0) / f,
                (v as f64 + 0.5 - h as f64 / 2.0) / f,
                1.0,
            )
            .normalize();
            let dz = dc.z as f32;
            let dir = crate::convert::v_to_g(&(world_from_cam.rotation * dc));
            let ray = Ray::new(origin, dir);
            let shade = |n: Vector, alb: f32| {
                alb * (0.25 + 0.75 * n.dot(light).abs().max(n.dot(-dir).max(0.0)).min(1.0))
            };
            let (depth, inten) = match q_all.cast_ray_and_get_normal(&ray, far / dz, true) {
                None => (far, 0.0),
                Some((hnd, hit)) => {
                    let ud = world.colliders.get(hnd).map(|c| c.user_data).unwrap_or(0);
                    if material::transparent(ud) {
                        let rim = 1.0 - hit.normal.dot(-dir).abs();
                        let sil = 0.35 + 0.65 * rim;
                        let key = view_key
                            ^ ((u as u64) << 20)
                            ^ ((v as u64) << 40)
                            ^ hnd.into_raw_parts().0 as u64;
                        let noise = hash_normal(key) * cfg.transparent_depth_noise as f32;
                        let (bd, bi) = match q_opaque.cast_ray_and_get_normal(&ray, far / dz, true)
                        {
                            None => (far, 0.0),
                            Some((h2, hit2)) => {
                                let ud2 = world.colliders.get(h2).map(|c| c.user_data).unwrap_or(0);
                                (
                                    hit2.time_of_impact * dz,
                                    shade(hit2.normal, material::albedo(ud2)),
                                )
                            }
                        };
                        ((bd + noise).clamp(0.0, far), 0.5 * bi + 0.5 * sil)
                    } else {
                        (
                            hit.time_of_impact * dz,
                            shade(hit.normal, material::albedo(ud)),
                        )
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
