//! Demonstration datasets: recording with hire-sim's generator (`write_dataset`, the format
//! hire-bench trains on) and reading (`read_dataset`) into dicts of NumPy arrays.

use crate::convert::{
    arr1, arr2, decision_dict, image_array, metrics_dict, pose_to_array, stages_dict,
};
use crate::env::sim_config;
use crate::err;
use crate::expert::{expert_config, expert_parts};
use hire_core::dataset::Episode;
use hire_core::{AuthorityArbiter, HybridController, Image};
use hire_sim::dataset::{read_dataset, write_dataset, DatasetConfig};
use hire_sim::expert::RecordConfig;
use hire_sim::TaskKind;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// `record_dataset(path, task, episodes=10, seed=0, images=True, threads=1, overlay=None,
/// overlay_file=None, **expert)`: generate expert demonstrations with hire-sim's own 1 kHz
/// expert loop and hire-bench's arbiter and controller, and write them to `path` (episode `i`
/// uses the sim seed `episode_seed(seed, task, i)`). Returns the manifest's per-stage success
/// counts `{stage: (successes, episodes)}`.
#[pyfunction]
#[pyo3(signature = (path, task, episodes=10, seed=0, images=true, threads=1, overlay=None, overlay_file=None, **expert))]
#[allow(clippy::too_many_arguments)]
pub fn record_dataset<'py>(
    py: Python<'py>,
    path: PathBuf,
    task: &str,
    episodes: usize,
    seed: u64,
    images: bool,
    threads: usize,
    overlay: Option<Bound<'py, PyDict>>,
    overlay_file: Option<PathBuf>,
    expert: Option<Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let kind: TaskKind = task.parse().map_err(crate::err)?;
    let cfg = DatasetConfig {
        episodes,
        seed,
        sim: sim_config(task, overlay.as_ref(), overlay_file)?,
        expert: expert_config(expert.as_ref())?,
        record: RecordConfig {
            images,
            ..RecordConfig::default()
        },
        threads: Some(threads.max(1)),
        progress: false,
    };
    let manifest = py
        .detach(|| {
            let parts = || -> (Box<dyn AuthorityArbiter>, Box<dyn HybridController>) {
                // Default parameters always validate; the limits are hire_core's defaults.
                let (a, c) = expert_parts(&hire_core::Limits::default())
                    .expect("default expert parts are valid");
                (Box::new(a), Box::new(c))
            };
            write_dataset(&path, kind, &cfg, &parts)
        })
        .map_err(crate::err)?;
    let d = PyDict::new(py);
    for (name, k, n) in manifest.stage_success() {
        d.set_item(name, (k, n))?;
    }
    Ok(d)
}

/// `load_dataset(path) -> list of episodes`, each a dict of NumPy arrays (see python/README.md).
#[pyfunction]
pub fn load_dataset<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyList>> {
    let (_manifest, eps) = py.detach(|| read_dataset(&path)).map_err(crate::err)?;
    let out = PyList::empty(py);
    for ep in &eps {
        out.append(episode_dict(py, ep)?)?;
    }
    Ok(out)
}

/// Stack same-shaped images `[M, H, W, C]`; `None` when there are none.
fn stack<'py>(py: Python<'py>, imgs: &[&Image]) -> PyResult<Option<Bound<'py, PyAny>>> {
    let Some(first) = imgs.first() else {
        return Ok(None);
    };
    let (h, w, c) = (first.height, first.width, first.channels);
    if imgs
        .iter()
        .any(|i| (i.height, i.width, i.channels) != (h, w, c))
    {
        return Err(err(format!(
            "images of view `{}` have different shapes in one episode",
            first.name
        )));
    }
    let data: Vec<f32> = imgs.iter().flat_map(|i| i.data.iter().copied()).collect();
    Ok(Some(image_array(py, data, Some(imgs.len()), h, w, c)?))
}

fn i64s<'py>(py: Python<'py>, v: Vec<i64>) -> Bound<'py, PyArray1<i64>> {
    PyArray1::from_vec(py, v)
}

fn bools<'py>(py: Python<'py>, v: Vec<bool>) -> Bound<'py, PyArray1<bool>> {
    PyArray1::from_vec(py, v)
}

fn wrench6(w: &hire_core::Wrench) -> [f64; 6] {
    let v = w.as_vector();
    [v[0], v[1], v[2], v[3], v[4], v[5]]
}

fn episode_dict<'py>(py: Python<'py>, ep: &Episode) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let meta = PyDict::new(py);
    meta.set_item("task", &ep.meta.task)?;
    meta.set_item("seed", ep.meta.seed)?;
    meta.set_item("instruction", &ep.meta.instruction)?;
    meta.set_item("stages", stages_dict(py, &ep.meta.stages)?)?;
    meta.set_item("metrics", metrics_dict(py, &ep.meta.metrics)?)?;
    meta.set_item("duration_s", ep.meta.duration_s)?;
    meta.set_item("success", ep.meta.stages.iter().all(|s| s.success))?;
    d.set_item("meta", meta)?;

    // The 100 Hz F/T stream.
    let t: Vec<f64> = ep.wrench.iter().map(|s| s.t.as_secs_f64()).collect();
    let w: Vec<[f64; 6]> = ep.wrench.iter().map(|s| wrench6(&s.wrench)).collect();
    d.set_item("wrench_t", arr1(py, &t))?;
    d.set_item("wrench", arr2(py, &w)?)?;

    // Reasoner samples (5 Hz).
    let r = PyDict::new(py);
    let rs = &ep.reasoner;
    r.set_item(
        "t",
        arr1(
            py,
            &rs.iter().map(|s| s.obs.t.as_secs_f64()).collect::<Vec<_>>(),
        ),
    )?;
    r.set_item(
        "tcp_pose",
        arr2(
            py,
            &rs.iter()
                .map(|s| pose_to_array(&s.obs.tcp_pose))
                .collect::<Vec<_>>(),
        )?,
    )?;
    r.set_item(
        "tcp_twist",
        arr2(
            py,
            &rs.iter()
                .map(|s| wrench6_twist(&s.obs.tcp_twist))
                .collect::<Vec<_>>(),
        )?,
    )?;
    r.set_item(
        "gripper",
        arr1(py, &rs.iter().map(|s| s.obs.gripper).collect::<Vec<_>>()),
    )?;
    r.set_item(
        "wrench",
        arr2(
            py,
            &rs.iter()
                .map(|s| wrench6(&s.obs.wrench))
                .collect::<Vec<_>>(),
        )?,
    )?;
    let h = rs.iter().map(|s| s.target.actions.len()).max().unwrap_or(0);
    let mut tp: Vec<f64> = Vec::with_capacity(rs.len() * h * 7);
    let mut tg: Vec<f64> = Vec::with_capacity(rs.len() * h);
    for s in rs {
        for k in 0..h {
            // Chunks have one length per dataset; a shorter one repeats its last action.
            let a = s.target.actions.get(k).or(s.target.actions.last());
            match a {
                Some(a) => {
                    tp.extend(pose_to_array(&a.tcp_target));
                    tg.push(a.gripper);
                }
                None => {
                    tp.extend([f64::NAN; 7]);
                    tg.push(f64::NAN);
                }
            }
        }
    }
    r.set_item(
        "target_pose",
        PyArray1::from_vec(py, tp).reshape([rs.len(), h, 7])?,
    )?;
    r.set_item(
        "target_gripper",
        PyArray1::from_vec(py, tg).reshape([rs.len(), h])?,
    )?;
    r.set_item("target_dt", rs.first().map(|s| s.target.dt).unwrap_or(0.1))?;
    r.set_item(
        "stage",
        rs.iter().map(|s| s.stage.clone()).collect::<Vec<_>>(),
    )?;
    r.set_item(
        "in_contact",
        bools(py, rs.iter().map(|s| s.in_contact).collect()),
    )?;
    r.set_item(
        "decision_label",
        i64s(
            py,
            rs.iter()
                .map(|s| s.decision.as_ref().map(|d| d.label as i64).unwrap_or(-1))
                .collect(),
        ),
    )?;
    let decisions = PyList::empty(py);
    for s in rs {
        decisions.append(decision_dict(py, s.decision.as_ref())?)?;
    }
    r.set_item("decision", decisions)?;
    let mut by_view: BTreeMap<&str, (Vec<i64>, Vec<&Image>)> = BTreeMap::new();
    for (i, s) in rs.iter().enumerate() {
        for v in &s.obs.views {
            let e = by_view.entry(v.name.as_str()).or_default();
            e.0.push(i as i64);
            e.1.push(v);
        }
    }
    let views = PyDict::new(py);
    for (name, (idx, imgs)) in by_view {
        let v = PyDict::new(py);
        v.set_item("index", i64s(py, idx))?;
        v.set_item("images", stack(py, &imgs)?)?;
        views.set_item(name, v)?;
    }
    r.set_item("views", views)?;
    d.set_item("reasoner", r)?;

    // Executor samples (50 Hz, in contact).
    let x = PyDict::new(py);
    let es = &ep.executor;
    x.set_item(
        "t",
        arr1(
            py,
            &es.iter()
                .map(|s| s.state.t.as_secs_f64())
                .collect::<Vec<_>>(),
        ),
    )?;
    x.set_item(
        "tcp_pose",
        arr2(
            py,
            &es.iter()
                .map(|s| pose_to_array(&s.state.tcp_pose))
                .collect::<Vec<_>>(),
        )?,
    )?;
    x.set_item(
        "tcp_twist",
        arr2(
            py,
            &es.iter()
                .map(|s| wrench6_twist(&s.state.tcp_twist))
                .collect::<Vec<_>>(),
        )?,
    )?;
    x.set_item(
        "gripper",
        arr1(py, &es.iter().map(|s| s.state.gripper).collect::<Vec<_>>()),
    )?;
    x.set_item(
        "wrench",
        arr2(
            py,
            &es.iter()
                .map(|s| wrench6(&s.state.wrench_tcp))
                .collect::<Vec<_>>(),
        )?,
    )?;
    x.set_item(
        "interval",
        i64s(py, es.iter().map(|s| s.interval as i64).collect()),
    )?;
    x.set_item(
        "pose_target",
        arr2(
            py,
            &es.iter()
                .map(|s| pose_to_array(&s.expert.pose_target))
                .collect::<Vec<_>>(),
        )?,
    )?;
    x.set_item(
        "wrench_target",
        arr2(
            py,
            &es.iter()
                .map(|s| {
                    let v = &s.expert.wrench_target;
                    [v[0], v[1], v[2], v[3], v[4], v[5]]
                })
                .collect::<Vec<_>>(),
        )?,
    )?;
    let fa: Vec<bool> = es.iter().flat_map(|s| s.expert.force_axes).collect();
    x.set_item("force_axes", bools(py, fa).reshape([es.len(), 6])?)?;
    x.set_item(
        "frame",
        arr2(
            py,
            &es.iter()
                .map(|s| pose_to_array(&s.expert.frame))
                .collect::<Vec<_>>(),
        )?,
    )?;
    x.set_item(
        "target_gripper",
        arr1(py, &es.iter().map(|s| s.expert.gripper).collect::<Vec<_>>()),
    )?;
    let wrist: Vec<(i64, &Image)> = es
        .iter()
        .enumerate()
        .filter_map(|(i, s)| s.wrist.as_ref().map(|w| (i as i64, w)))
        .collect();
    x.set_item("wrist_index", i64s(py, wrist.iter().map(|w| w.0).collect()))?;
    x.set_item(
        "wrist",
        stack(py, &wrist.iter().map(|w| w.1).collect::<Vec<_>>())?,
    )?;
    d.set_item("executor", x)?;

    // Contact intervals.
    let ivs = PyList::empty(py);
    for iv in &ep.intervals {
        let e = PyDict::new(py);
        e.set_item("start", iv.start.as_secs_f64())?;
        e.set_item("end", iv.end.as_secs_f64())?;
        e.set_item("manifold", &iv.manifold)?;
        e.set_item("entry_pose", arr1(py, &pose_to_array(&iv.entry.tcp_pose)))?;
        let tr: Vec<[f64; 7]> = iv
            .entry
            .trace
            .iter()
            .map(|s| {
                let w = wrench6(&s.wrench);
                [s.t.as_secs_f64(), w[0], w[1], w[2], w[3], w[4], w[5]]
            })
            .collect();
        e.set_item("entry_trace", arr2(py, &tr)?)?;
        e.set_item("manifold_params", metrics_dict(py, &iv.manifold_params)?)?;
        ivs.append(e)?;
    }
    d.set_item("intervals", ivs)?;
    Ok(d)
}

fn wrench6_twist(t: &hire_core::Twist) -> [f64; 6] {
    let v = t.as_vector();
    [v[0], v[1], v[2], v[3], v[4], v[5]]
}
