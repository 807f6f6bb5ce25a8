//! The exact import: a dataset written by [`super::export_episodes`] → its `hire/` tables
//! (`hire/wrench`, `hire/frames`, `hire/executor`), the [`EPISODE_COLUMN`] of
//! `meta/episodes` and the manifest in `meta/info.json` → the native episodes, bit for bit.

use super::{
    f32_from_le, from_json, EpisodeExtra, EPISODES_FILE, EPISODE_COLUMN, EXECUTOR_DIR, FRAMES_DIR,
    WRENCH_DIR,
};
use crate::interop::table::{layout, Table};
use crate::interop::{InteropError, Result};
use hire_core::dataset::{Episode, ExecutorSample, ReasonerSample};
use hire_core::{Frame, Image, Instant, Wrench, WrenchSample};
use hire_sim::dataset::Manifest;
use serde_json::Value;
use std::path::Path;

/// `items` by their episode index `eps`, for `n` episodes.
fn group<T>(eps: &[i64], items: Vec<T>, n: usize, path: &Path) -> Result<Vec<Vec<T>>> {
    let mut out: Vec<Vec<T>> = (0..n).map(|_| vec![]).collect();
    for (e, x) in eps.iter().zip(items) {
        let slot = usize::try_from(*e)
            .ok()
            .and_then(|i| out.get_mut(i))
            .ok_or_else(|| layout(path, format!("episode_index {e} out of range (0..{n})")))?;
        slot.push(x);
    }
    Ok(out)
}

/// Fill `img` from the little-endian f32 `px` at `at`, and move `at` past it.
fn take_pixels(path: &Path, img: &mut Image, px: &[u8], at: &mut usize) -> Result<()> {
    let len = img.width * img.height * img.channels * 4;
    let bytes = px
        .get(*at..*at + len)
        .ok_or_else(|| layout(path, format!("`pixels` too short for view `{}`", img.name)))?;
    img.data = f32_from_le(bytes);
    *at += len;
    Ok(())
}

/// One row of a `hire/frames` or `hire/executor` table: the sample's JSON and its pixels.
type SampleRow = (String, Vec<u8>);

/// The rows of a `hire/frames` or `hire/executor` table, by episode.
fn sample_rows(t: &Table, n: usize) -> Result<Vec<Vec<SampleRow>>> {
    let ep = t.i64("episode_index")?;
    let rows: Vec<SampleRow> = t
        .str("sample")?
        .into_iter()
        .zip(t.binary("pixels")?)
        .collect();
    group(&ep, rows, n, &t.path)
}

/// The `hire/wrench` rows of one episode as samples in `frame`.
fn wrench_samples(
    path: &Path,
    rows: Vec<(i64, Vec<f64>)>,
    frame: Frame,
) -> Result<Vec<WrenchSample>> {
    rows.into_iter()
        .map(|(t, v)| {
            if v.len() != 6 {
                return Err(layout(
                    path,
                    format!("a wrench row has {} values, expected 6", v.len()),
                ));
            }
            Ok(WrenchSample {
                t: Instant::from_micros(t.max(0) as u64),
                wrench: Wrench::from_vector(frame, nalgebra::Vector6::from_column_slice(&v)),
            })
        })
        .collect()
}

/// The reasoner samples of one episode, pixels put back.
fn reasoner_samples(path: &Path, rows: Vec<SampleRow>) -> Result<Vec<ReasonerSample>> {
    let mut reasoner = Vec::with_capacity(rows.len());
    for (s, px) in rows {
        let mut r: ReasonerSample = from_json(path, "sample", &s)?;
        let mut at = 0;
        for v in &mut r.obs.views {
            take_pixels(path, v, &px, &mut at)?;
        }
        reasoner.push(r);
    }
    Ok(reasoner)
}

/// The executor samples of one episode, wrist pixels put back.
fn executor_samples(path: &Path, rows: Vec<SampleRow>) -> Result<Vec<ExecutorSample>> {
    let mut executor = Vec::with_capacity(rows.len());
    for (s, px) in rows {
        let mut x: ExecutorSample = from_json(path, "sample", &s)?;
        if let Some(w) = &mut x.wrist {
            take_pixels(path, w, &px, &mut 0)?;
        }
        executor.push(x);
    }
    Ok(executor)
}

/// Read a dataset written by [`super::export_episodes`] back exactly.
pub(super) fn read_exact(dir: &Path, info: &Value) -> Result<(Manifest, Vec<Episode>)> {
    let info_path = dir.join("meta/info.json");
    let manifest: Manifest =
        serde_json::from_value(info["hire"]["manifest"].clone()).map_err(|e| {
            InteropError::Json {
                path: info_path.clone(),
                message: format!("hire.manifest: {e}"),
            }
        })?;
    let eps_t = Table::read(&dir.join(EPISODES_FILE))?;
    let extras: Vec<EpisodeExtra> = eps_t
        .str(EPISODE_COLUMN)?
        .iter()
        .map(|s| from_json(&eps_t.path, EPISODE_COLUMN, s))
        .collect::<Result<_>>()?;
    let n = extras.len();
    let wt = Table::read_dir(&dir.join(WRENCH_DIR))?;
    let w_ep = wt.i64("episode_index")?;
    let w_t = wt.i64("t_us")?;
    let w_v = wt.f64_rows("wrench")?;
    let samples: Vec<(i64, Vec<f64>)> = w_t.into_iter().zip(w_v).collect();
    let wrench = group(&w_ep, samples, n, &wt.path)?;
    let ft = Table::read_dir(&dir.join(FRAMES_DIR))?;
    let frames = sample_rows(&ft, n)?;
    let xt = Table::read_dir(&dir.join(EXECUTOR_DIR))?;
    let exec = sample_rows(&xt, n)?;
    let mut episodes = Vec::with_capacity(n);
    for (((ex, ws), fs), xs) in extras.into_iter().zip(wrench).zip(frames).zip(exec) {
        episodes.push(Episode {
            wrench: wrench_samples(&wt.path, ws, ex.wrench_frame)?,
            reasoner: reasoner_samples(&ft.path, fs)?,
            executor: executor_samples(&xt.path, xs)?,
            meta: ex.meta,
            intervals: ex.intervals,
        });
    }
    if manifest.episodes.len() != episodes.len() {
        return Err(layout(
            &info_path,
            format!(
                "hire.manifest lists {} episodes, {EPISODES_FILE} has {}",
                manifest.episodes.len(),
                episodes.len()
            ),
        ));
    }
    Ok((manifest, episodes))
}
