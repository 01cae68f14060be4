//! DTW against dtaidistance 2.5.1 (`scripts/goldens/dtw_goldens.py`):
//! distance to 1e-12 relative and the warping path identical, plus
//! hand-checked cases, properties and input errors.

use std::time::Instant;

use apprentice_learner::lfd::dtw::{self, Dtw, DtwError, Sequence};
use serde::Deserialize;

/// Relative tolerance on the distance against the golden.
const REL_TOL: f64 = 1e-12;

#[derive(Deserialize)]
struct Golden {
    generator: String,
    reference: Reference,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Reference {
    dtaidistance: String,
    numpy: String,
    python: String,
}

#[derive(Deserialize)]
struct Case {
    name: String,
    dim: usize,
    len_a: usize,
    len_b: usize,
    window: Option<usize>,
    /// Row-major points.
    a: Vec<f64>,
    b: Vec<f64>,
    distance: f64,
    /// `distance` as IEEE 754 bits (serde_json's default float parsing can
    /// be 1 ulp off on 17-digit decimals).
    distance_bits: u64,
    /// The C library's distance (cross-check in the generator).
    distance_c: f64,
    path: Vec<(usize, usize)>,
    /// Whether dtaidistance's C path equals the (pure-Python) golden.
    path_c_equal: bool,
}

fn load() -> Golden {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/dtw_golden.json");
    let text = std::fs::read_to_string(path).expect("read the DTW golden file");
    serde_json::from_str(&text).expect("parse the DTW golden file")
}

fn points3(flat: &[f64]) -> Vec<[f64; 3]> {
    flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

fn points_dyn(flat: &[f64], dim: usize) -> Vec<Vec<f64>> {
    flat.chunks_exact(dim).map(<[f64]>::to_vec).collect()
}

fn rel_err(x: f64, reference: f64) -> f64 {
    if reference == 0.0 {
        x.abs()
    } else {
        ((x - reference) / reference).abs()
    }
}

/// Distance (two rows), alignment (full matrix) and the free functions on
/// one case; returns (distance, path) after checking they agree bitwise.
fn run<P: dtw::Point>(
    ws: &mut Dtw,
    a: &[P],
    b: &[P],
    window: Option<usize>,
) -> (f64, Vec<(usize, usize)>) {
    let d_rows = ws.distance(a, b, window).expect("distance");
    let (d_align, path) = {
        let al = ws.align(a, b, window).expect("align");
        (al.distance(), al.path().to_vec())
    };
    assert_eq!(
        d_rows.to_bits(),
        d_align.to_bits(),
        "two-row vs full-matrix distance"
    );
    let (path_free, d_free) = dtw::warping_path(a, b, window).expect("warping_path");
    assert_eq!(path_free, path);
    assert_eq!(d_free.to_bits(), d_align.to_bits());
    assert_eq!(
        dtw::distance(a, b, window).expect("distance").to_bits(),
        d_rows.to_bits()
    );
    (d_rows, path)
}

#[test]
fn golden_distance_and_path() {
    let golden = load();
    println!(
        "goldens: {} cases from {} (dtaidistance {}, numpy {}, python {})",
        golden.cases.len(),
        golden.generator,
        golden.reference.dtaidistance,
        golden.reference.numpy,
        golden.reference.python
    );
    assert_eq!(golden.reference.dtaidistance, "2.5.1");
    let mut ws = Dtw::new();
    let (mut max_rel, mut max_rel_c, mut bit_equal, mut c_differs) = (0.0_f64, 0.0_f64, 0, 0);
    for case in &golden.cases {
        assert_eq!(case.a.len(), case.len_a * case.dim, "{}", case.name);
        assert_eq!(case.b.len(), case.len_b * case.dim, "{}", case.name);
        let (d, path) = match case.dim {
            1 => run(&mut ws, &case.a, &case.b, case.window),
            3 => run(&mut ws, &points3(&case.a), &points3(&case.b), case.window),
            other => panic!("{}: unexpected dimension {other}", case.name),
        };
        // The run-time-dimension points must give the same bits.
        let (d_dyn, path_dyn) = run(
            &mut ws,
            &points_dyn(&case.a, case.dim),
            &points_dyn(&case.b, case.dim),
            case.window,
        );
        assert_eq!(d_dyn.to_bits(), d.to_bits(), "{}", case.name);
        assert_eq!(path_dyn, path, "{}", case.name);

        let golden_d = f64::from_bits(case.distance_bits);
        assert!(
            rel_err(case.distance, golden_d) <= f64::EPSILON,
            "{}: bits",
            case.name
        );
        let rel = rel_err(d, golden_d);
        assert!(
            rel <= REL_TOL,
            "{}: distance {d} vs golden {golden_d} (rel {rel:e})",
            case.name
        );
        assert_eq!(
            path, case.path,
            "{}: path differs from the golden",
            case.name
        );
        max_rel = max_rel.max(rel);
        max_rel_c = max_rel_c.max(rel_err(d, case.distance_c));
        bit_equal += usize::from(d.to_bits() == case.distance_bits);
        c_differs += usize::from(!case.path_c_equal);
    }
    println!(
        "distance: max relative error {max_rel:e} vs dtaidistance (Python), {max_rel_c:e} vs its C \
         library; bit-identical in {bit_equal}/{} cases",
        golden.cases.len()
    );
    println!(
        "path: identical in {0}/{0} cases, {c_differs} of them ties where the C library's path differs",
        golden.cases.len()
    );
}

#[test]
fn hand_checked_cases() {
    // A repeated sample in b: distance 0, the repeat aligned with a[1].
    let (path, d) = dtw::warping_path(&[0.0, 1.0, 2.0], &[0.0, 1.0, 1.0, 2.0], None).unwrap();
    assert_eq!(d, 0.0);
    assert_eq!(path, [(0, 0), (1, 1), (1, 2), (2, 3)]);
    // Still feasible with the narrowest window (the band widens by |n - m|).
    let (path_w1, d_w1) =
        dtw::warping_path(&[0.0, 1.0, 2.0], &[0.0, 1.0, 1.0, 2.0], Some(1)).unwrap();
    assert_eq!((path_w1, d_w1), (path, 0.0));

    // All costs 1: D rows [1 2 3], [2 2 3]; the diagonal wins the tie at
    // the corner, then only left is finite.
    let (path, d) = dtw::warping_path(&[1.0, 1.0], &[0.0, 2.0, 0.0], None).unwrap();
    assert_eq!(d, 3.0_f64.sqrt());
    assert_eq!(path, [(0, 0), (0, 1), (1, 2)]);

    // All costs 0: diagonal first, then up over left.
    let (path, d) = dtw::warping_path(&[0.0, 0.0, 0.0], &[0.0, 0.0], None).unwrap();
    assert_eq!(d, 0.0);
    assert_eq!(path, [(0, 0), (1, 0), (2, 1)]);

    // Window 1 with equal lengths is the Euclidean distance, on the diagonal.
    let a = [0.0, 0.0, 0.0];
    let b = [1.0, 2.0, 3.0];
    let (path, d) = dtw::warping_path(&a, &b, Some(1)).unwrap();
    assert_eq!(d, 14.0_f64.sqrt());
    assert_eq!(path, [(0, 0), (1, 1), (2, 2)]);
    // Without the window b's later samples all align with a's last.
    let d_free = dtw::distance(&a, &b, None).unwrap();
    assert_eq!(d_free, 14.0_f64.sqrt());

    // 3-D: squared Euclidean per pair, accumulated, sqrt at the end.
    let a3 = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
    let b3 = [[0.0, 0.0, 1.0], [1.0, 2.0, 0.0]];
    let mut ws = Dtw::new();
    let al = ws.align(&a3, &b3, None).unwrap();
    assert_eq!(al.path(), [(0, 0), (1, 1)]);
    assert_eq!(al.distance(), 5.0_f64.sqrt());
    let norms: Vec<_> = al.error_norms().collect();
    assert_eq!(norms[0].l2, 1.0);
    assert_eq!(norms[0].linf, 1.0);
    assert_eq!(norms[1].l2, 2.0);
    assert_eq!(norms[1].linf, 2.0);

    // Single points.
    assert_eq!(
        dtw::warping_path(&[2.0], &[5.0], None).unwrap(),
        (vec![(0, 0)], 3.0)
    );
    println!("hand-checked cases: ok");
}

/// SplitMix64: reproducible test data without a dependency.
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }

    fn points3(&mut self, n: usize) -> Vec<[f64; 3]> {
        (0..n)
            .map(|_| [self.next_f64(), self.next_f64(), self.next_f64()])
            .collect()
    }
}

#[test]
fn properties() {
    let mut rng = Rng(7);
    let mut ws = Dtw::new();
    let mut checked = 0;
    for (n, m) in [(1, 1), (3, 9), (17, 11), (40, 40), (120, 90)] {
        let a = rng.points3(n);
        let b = rng.points3(m);
        for window in [None, Some(1), Some(3), Some(25)] {
            // Symmetry: the recursion is the same with rows and columns
            // swapped, so the distance is bit-identical; without ties
            // (random data) the path is the transpose.
            let d_ab = ws.distance(&a, &b, window).unwrap();
            let d_ba = ws.distance(&b, &a, window).unwrap();
            assert_eq!(d_ab.to_bits(), d_ba.to_bits(), "{n}x{m} {window:?}");
            let p_ab = ws.align(&a, &b, window).unwrap().path().to_vec();
            let p_ba: Vec<_> = ws
                .align(&b, &a, window)
                .unwrap()
                .path()
                .iter()
                .map(|&(i, j)| (j, i))
                .collect();
            assert_eq!(p_ab, p_ba, "{n}x{m} {window:?}");
            // Path shape: corners, unit steps, inside the band.
            assert_eq!(p_ab.first(), Some(&(0, 0)));
            assert_eq!(p_ab.last(), Some(&(n - 1, m - 1)));
            for w in p_ab.windows(2) {
                let (di, dj) = (w[1].0 - w[0].0, w[1].1 - w[0].1);
                assert!(di <= 1 && dj <= 1 && di + dj >= 1, "{w:?}");
            }
            if let Some(win) = window {
                for &(i, j) in &p_ab {
                    assert!(i < j + win + n.saturating_sub(m) && j < i + win + m.saturating_sub(n));
                }
            }
            // A window never lowers the distance; a huge one is no band.
            let d_free = ws.distance(&a, &b, None).unwrap();
            assert!(d_ab >= d_free);
            assert_eq!(ws.distance(&a, &b, Some(usize::MAX)), Ok(d_free));
            assert_eq!(ws.distance(&a, &b, Some(n.max(m))), Ok(d_free));

            // Identity: 0 on the diagonal.
            let al = ws.align(&a, &a, window).unwrap();
            assert_eq!(al.distance(), 0.0);
            assert!(al.path().iter().enumerate().all(|(k, &p)| p == (k, k)));
            assert_eq!(al.path().len(), n);
            checked += 1;
        }
    }
    println!("properties: {checked} sequence pairs x windows checked");
}

#[test]
fn input_errors() {
    let mut ws = Dtw::new();
    let empty: [f64; 0] = [];
    assert_eq!(
        ws.distance(&empty, &[1.0], None),
        Err(DtwError::Empty(Sequence::A))
    );
    assert_eq!(
        ws.align(&[1.0], &empty, None).err(),
        Some(DtwError::Empty(Sequence::B))
    );
    assert_eq!(
        ws.distance(&[1.0], &[1.0], Some(0)),
        Err(DtwError::ZeroWindow)
    );
    assert_eq!(
        ws.align(&[1.0], &[1.0], Some(0)).err(),
        Some(DtwError::ZeroWindow)
    );

    let no_dim: [[f64; 0]; 2] = [[], []];
    assert_eq!(
        ws.distance(&no_dim, &no_dim, None),
        Err(DtwError::ZeroDimension)
    );

    let a = vec![vec![0.0, 1.0], vec![1.0, 1.0]];
    let b = vec![vec![0.0, 1.0], vec![1.0]];
    assert_eq!(
        ws.align(&a, &b, None).err(),
        Some(DtwError::DimensionMismatch {
            sequence: Sequence::B,
            index: 1,
            expected: 2,
            found: 1
        })
    );

    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let a = [[0.0, 0.0, 0.0], [0.0, bad, 0.0]];
        let b = [[0.0; 3]];
        let want = DtwError::NotFinite {
            sequence: Sequence::A,
            index: 1,
            coord: 1,
        };
        assert_eq!(ws.distance(&a, &b, None), Err(want.clone()));
        assert_eq!(ws.align(&a, &b, None).err(), Some(want));
    }

    // Finite inputs whose costs overflow.
    let big = [1e200, -1e200];
    assert_eq!(ws.distance(&big, &[-1e200], None), Err(DtwError::Overflow));
    assert_eq!(
        ws.align(&big, &[-1e200], Some(1)).err(),
        Some(DtwError::Overflow)
    );

    // The workspace is still usable after errors.
    assert_eq!(ws.distance(&[1.0, 2.0], &[1.0, 2.0], None), Ok(0.0));
    println!("input errors: {}", DtwError::ZeroWindow);
}

#[test]
fn eq4_terms_and_timing() {
    // A smooth golden case: the eq. 4 terms along its path.
    let golden = load();
    let case = golden
        .cases
        .iter()
        .find(|c| c.name == "smooth3d_shift_120x100_wNone")
        .expect("smooth 3-D case");
    let (a, b) = (points3(&case.a), points3(&case.b));
    let mut ws = Dtw::new();
    let al = ws.align(&a, &b, None).unwrap();
    let mut sum = 0.0;
    for (norms, (x, y)) in al.error_norms().zip(al.pairs()) {
        let e = [x[0] - y[0], x[1] - y[1], x[2] - y[2]];
        let l2 = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
        let linf = e.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        assert_eq!((norms.l2, norms.linf), (l2, linf));
        sum += norms.l2 + norms.linf;
    }
    println!(
        "eq. 4 on {}: {} pairs, sum ||e||_2 + ||e||_inf = {sum:.6} m, DTW distance {:.6} m",
        case.name,
        al.path().len(),
        al.distance()
    );

    // Timing of the optimiser's call (a few hundred 3-D points), warm
    // workspace.
    let profile = if cfg!(debug_assertions) {
        "test profile, opt-level 1"
    } else {
        "release"
    };
    let mut rng = Rng(11);
    let (a, b) = (rng.points3(300), rng.points3(280));
    let reps = 20;
    for window in [None, Some(30)] {
        let t0 = Instant::now();
        let mut acc = 0.0;
        for _ in 0..reps {
            acc += ws.distance(&a, &b, window).unwrap();
        }
        let distance_us = t0.elapsed().as_secs_f64() * 1e6 / f64::from(reps);
        let t0 = Instant::now();
        for _ in 0..reps {
            acc += ws
                .align(&a, &b, window)
                .unwrap()
                .error_norms()
                .map(|n| n.l2 + n.linf)
                .sum::<f64>();
        }
        let align_us = t0.elapsed().as_secs_f64() * 1e6 / f64::from(reps);
        assert!(acc.is_finite());
        println!(
            "300x280 3-D, window {window:?}: distance {distance_us:.0} us, align + eq. 4 terms \
             {align_us:.0} us per call ({profile})"
        );
    }
}
