//! Datasets: bit-exact round trip, determinism by seed (independent of thread count).

use hire_sim::dataset::{
    generate, read_dataset, read_episode, write_dataset, write_episode, DatasetConfig,
};
use hire_sim::testing::parts;
use hire_sim::{CameraConfig, SimConfig, TaskKind};

fn small(episodes: usize, threads: usize) -> DatasetConfig {
    DatasetConfig {
        episodes,
        seed: 5,
        sim: SimConfig {
            camera: CameraConfig {
                width: 16,
                height: 16,
                ..Default::default()
            },
            ..Default::default()
        },
        threads: Some(threads),
        progress: false,
        ..Default::default()
    }
}

#[test]
fn episode_round_trips_bit_exactly() {
    let eps = generate(TaskKind::Latch, &small(1, 1), &parts).unwrap();
    let ep = &eps[0];
    assert!(!ep.wrench.is_empty() && !ep.reasoner.is_empty() && !ep.executor.is_empty());
    assert!(ep.reasoner.iter().all(|r| r.obs.views.len() == 2));
    assert!(ep.executor.iter().any(|e| e.wrist.is_some()));
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("ep");
    write_episode(&stem, ep).unwrap();
    let back = read_episode(&stem).unwrap();
    assert!(back.meta == ep.meta, "meta differs");
    assert!(back.wrench == ep.wrench, "wrench differs");
    assert!(back.intervals == ep.intervals, "intervals differ");
    for (i, (a, b)) in back.reasoner.iter().zip(&ep.reasoner).enumerate() {
        assert!(a.obs.views == b.obs.views, "reasoner {i} images differ");
        assert!(a.obs == b.obs, "reasoner {i} obs differs");
        assert!(a.target == b.target, "reasoner {i} target differs");
        assert!(a == b, "reasoner {i} differs");
    }
    for (i, (a, b)) in back.executor.iter().zip(&ep.executor).enumerate() {
        assert!(
            a.state == b.state,
            "executor {i} state differs: {:?} vs {:?}",
            a.state,
            b.state
        );
        assert!(a == b, "executor {i} differs");
    }
    assert!(back == *ep);
}

#[test]
fn same_seed_gives_identical_bytes_regardless_of_threads() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let ma = write_dataset(a.path(), TaskKind::Latch, &small(2, 1), &parts).unwrap();
    let mb = write_dataset(b.path(), TaskKind::Latch, &small(2, 2), &parts).unwrap();
    for e in &ma.episodes {
        for ext in ["json", "safetensors"] {
            let fa = std::fs::read(a.path().join(&e.file).with_extension(ext)).unwrap();
            let fb = std::fs::read(b.path().join(&e.file).with_extension(ext)).unwrap();
            assert!(fa == fb, "{} .{ext} differs", e.file);
        }
    }
    assert_eq!(ma.episodes, mb.episodes);
    let (m, eps) = read_dataset(a.path()).unwrap();
    assert_eq!(eps.len(), 2);
    assert_eq!(m.stage_success().len(), 3);
    // Episodes differ from each other (different seeds).
    assert_ne!(eps[0].meta.seed, eps[1].meta.seed);
    assert_ne!(eps[0].wrench, eps[1].wrench);
}

#[test]
fn corrupted_dataset_files_give_errors_naming_the_file_never_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), TaskKind::Latch, &small(1, 1), &parts).unwrap();
    let read = || read_dataset(dir.path());
    for file in [
        "manifest.json",
        "episode_000000.json",
        "episode_000000.safetensors",
    ] {
        let t = hire_core::testing::check_reader(&dir.path().join(file), 0..120, read);
        assert!(t.errors >= 60, "{file}: {t:?}");
    }
    assert!(read().is_ok(), "the originals are restored");
}
