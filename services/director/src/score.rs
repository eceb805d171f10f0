//! How a programme compares with another: shots, frame-wise agreement, cut timing, and the
//! distance between two distributions of shot lengths.

/// A run of frames with one camera on air.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Run {
    pub state: usize,
    pub frames: usize,
    pub length_s: f64,
}

/// The runs of `on_air` (one entry per frame at `fps`), in order.
pub fn runs(on_air: &[usize], fps: f64) -> Vec<Run> {
    let mut out: Vec<Run> = Vec::new();
    for &state in on_air {
        match out.last_mut() {
            Some(run) if run.state == state => run.frames += 1,
            _ => out.push(Run {
                state,
                frames: 1,
                length_s: 0.0,
            }),
        }
    }
    for run in &mut out {
        run.length_s = run.frames as f64 / fps;
    }
    out
}

/// The lengths of the runs of `state` that the recording did not cut short (neither the
/// first nor the last), seconds.
pub fn complete_lengths(on_air: &[usize], fps: f64, state: Option<usize>) -> Vec<f64> {
    let all = runs(on_air, fps);
    let inner = all.len().saturating_sub(1);
    all.iter()
        .take(inner)
        .skip(1)
        .filter(|r| state.is_none_or(|s| r.state == s))
        .map(|r| r.length_s)
        .collect()
}

/// The share of frames on which `a` and `b` put the same camera on air.
pub fn agreement(a: &[usize], b: &[usize]) -> f64 {
    let n = a.len().min(b.len());
    if n == 0 {
        return 0.0;
    }
    a.iter().zip(b).filter(|(x, y)| x == y).count() as f64 / n as f64
}

/// The frames at which `on_air` cuts (the first frame of each new shot).
pub fn cuts(on_air: &[usize]) -> Vec<usize> {
    (1..on_air.len())
        .filter(|&i| on_air[i] != on_air[i - 1])
        .collect()
}

/// Of `reference`'s cuts, the share that `ours` matches with a cut within `window` frames
/// either side, each of ours matching one of the reference's at most; `None` when the
/// reference has no cut.
pub fn cuts_matched(reference: &[usize], ours: &[usize], window: usize) -> Option<f64> {
    if reference.is_empty() {
        return None;
    }
    let missed = unmatched(reference, ours, window).count();
    Some((reference.len() - missed) as f64 / reference.len() as f64)
}

/// The cuts of `reference` that [`cuts_matched`] leaves unmatched: each reference cut, in
/// order, takes the nearest of `ours` within `window` not taken yet.
pub fn unmatched<'a>(
    reference: &'a [usize],
    ours: &'a [usize],
    window: usize,
) -> impl Iterator<Item = usize> + 'a {
    let mut used = vec![false; ours.len()];
    reference.iter().copied().filter(move |&r| {
        let best = ours
            .iter()
            .enumerate()
            .filter(|(i, c)| !used[*i] && c.abs_diff(r) <= window)
            .min_by_key(|(_, c)| c.abs_diff(r))
            .map(|(i, _)| i);
        if let Some(i) = best {
            used[i] = true;
        }
        best.is_none()
    })
}

/// The two-sample Kolmogorov-Smirnov distance: the largest gap between the two empirical
/// distribution functions; `None` when either sample is empty.
pub fn ks_distance(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let sorted = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v
    };
    let (a, b) = (sorted(a), sorted(b));
    let (mut i, mut j, mut worst) = (0usize, 0usize, 0.0f64);
    while i < a.len() && j < b.len() {
        let x = a[i].min(b[j]);
        while i < a.len() && a[i] <= x {
            i += 1;
        }
        while j < b.len() && b[j] <= x {
            j += 1;
        }
        worst = worst.max((i as f64 / a.len() as f64 - j as f64 / b.len() as f64).abs());
    }
    Some(worst)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_and_cuts_follow_the_frames() {
        let on_air = [0, 0, 0, 1, 1, 0, 2, 2, 2, 2];
        let r = runs(&on_air, 2.0);
        assert_eq!(r.len(), 4);
        assert_eq!((r[0].state, r[0].frames, r[0].length_s), (0, 3, 1.5));
        assert_eq!((r[3].state, r[3].frames, r[3].length_s), (2, 4, 2.0));
        assert_eq!(cuts(&on_air), vec![3, 5, 6]);
        assert_eq!(complete_lengths(&on_air, 2.0, None), vec![1.0, 0.5]);
        assert_eq!(complete_lengths(&on_air, 2.0, Some(0)), vec![0.5]);
    }

    #[test]
    fn agreement_counts_frames() {
        assert_eq!(agreement(&[0, 0, 1, 1], &[0, 1, 1, 1]), 0.75);
        assert_eq!(agreement(&[], &[1]), 0.0);
    }

    #[test]
    fn a_cut_matches_one_cut_at_most() {
        // Two reference cuts near one of ours: one is matched.
        assert_eq!(cuts_matched(&[10, 12], &[11], 2), Some(0.5));
        assert_eq!(cuts_matched(&[10, 40], &[11, 39], 2), Some(1.0));
        assert_eq!(cuts_matched(&[10], &[13], 2), Some(0.0));
        // One of ours serves one reference cut: the second of two near it is missed.
        assert_eq!(unmatched(&[10, 12], &[11], 2).collect::<Vec<_>>(), [12]);
        assert_eq!(unmatched(&[10, 40], &[13, 39], 2).collect::<Vec<_>>(), [10]);
        assert_eq!(cuts_matched(&[], &[13], 2), None);
    }

    #[test]
    fn ks_is_the_largest_gap() {
        assert_eq!(ks_distance(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]), Some(0.0));
        assert_eq!(ks_distance(&[1.0, 2.0], &[3.0, 4.0]), Some(1.0));
        let d = ks_distance(&[1.0, 2.0, 3.0, 4.0], &[1.5, 2.5, 3.5, 4.5]).unwrap();
        assert!((d - 0.25).abs() < 1e-12, "{d}");
        // A 10 % stretch of a spread of lengths is seen.
        let a: Vec<f64> = (1..=200).map(|i| f64::from(i) * 0.1).collect();
        let b: Vec<f64> = a.iter().map(|x| x * 1.1).collect();
        assert!(ks_distance(&a, &b).unwrap() > 0.05);
        assert_eq!(ks_distance(&[], &[1.0]), None);
    }
}
