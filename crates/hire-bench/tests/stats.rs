//! Wilson intervals against published values, balanced accuracy, quantiles.

use hire_bench::stats::{balanced_accuracy, mean, quantile, std_dev, wilson, Z95};

#[test]
fn wilson_matches_newcombe_1998() {
    // Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (score, no continuity correction).
    for (k, n, lo, hi) in [
        (81, 263, 0.2553, 0.3662),
        (15, 148, 0.0624, 0.1605),
        (0, 20, 0.0, 0.1611),
        (1, 29, 0.0061, 0.1718),
    ] {
        let ci = wilson(k, n, Z95).unwrap();
        assert!((ci.lo - lo).abs() < 5e-5, "{k}/{n}: lo {} vs {lo}", ci.lo);
        assert!((ci.hi - hi).abs() < 5e-5, "{k}/{n}: hi {} vs {hi}", ci.hi);
        assert!((ci.p - k as f64 / n as f64).abs() < 1e-12);
    }
}

#[test]
fn wilson_edges_and_symmetry() {
    let all = wilson(30, 30, Z95).unwrap();
    assert_eq!(all.hi, 1.0);
    assert!((all.lo - 0.886_486_6).abs() < 1e-6, "{}", all.lo);
    let none = wilson(0, 30, Z95).unwrap();
    assert_eq!(none.lo, 0.0);
    assert!((none.hi - 0.113_513_4).abs() < 1e-6);
    // Symmetric under k -> n - k.
    let a = wilson(8, 30, Z95).unwrap();
    let b = wilson(22, 30, Z95).unwrap();
    assert!((a.lo - (1.0 - b.hi)).abs() < 1e-12 && (a.hi - (1.0 - b.lo)).abs() < 1e-12);
    assert!((a.lo - 0.141_826_6).abs() < 1e-6 && (a.hi - 0.444_479_6).abs() < 1e-6);
    assert!(wilson(1, 0, Z95).is_none());
    assert!(wilson(3, 2, Z95).is_none());
}

#[test]
fn balanced_accuracy_weighs_classes_equally() {
    // 9 of class 0 all right, 1 of class 1 wrong: accuracy 90 %, balanced 50 %.
    let mut pairs: Vec<(u8, Option<u8>)> = vec![(0, Some(0)); 9];
    pairs.push((1, Some(0)));
    assert_eq!(balanced_accuracy(&pairs), Some(0.5));
    // Undecodable predictions count as wrong.
    let pairs = [(0, Some(0)), (0, None), (1, Some(1)), (1, Some(1))];
    assert_eq!(balanced_accuracy(&pairs), Some(0.75));
    assert_eq!(balanced_accuracy::<u8>(&[]), None);
}

#[test]
fn means_and_quantiles() {
    assert_eq!(mean(&[1.0, 2.0, f64::NAN, 6.0]), Some(3.0));
    assert_eq!(mean(&[]), None);
    assert!((std_dev(&[1.0, 2.0, 3.0]).unwrap() - 1.0).abs() < 1e-12);
    let xs: Vec<f64> = (1..=100).map(f64::from).collect();
    assert!((quantile(&xs, 0.95).unwrap() - 95.05).abs() < 1e-9);
    assert_eq!(quantile(&xs, 0.0), Some(1.0));
    assert_eq!(quantile(&[], 0.5), None);
}
