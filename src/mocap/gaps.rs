//! Gap filling (§1.3): linear interpolation in time between the nearest valid samples of the
//! same marker; leading and trailing gaps take the nearest valid sample.

use crate::mocap::motion::Motion;

/// What gap filling did to one marker.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct GapReport {
    pub label: String,
    /// Samples that were missing and are now interpolated.
    pub filled: usize,
    /// True when the marker had no valid sample at all (left NaN; an error only if used).
    pub empty: bool,
}

/// Fills every marker's gaps in place and reports per marker how many samples were filled.
pub fn fill_gaps(motion: &mut Motion) -> Vec<GapReport> {
    let frames = motion.frames;
    let mut reports = Vec::with_capacity(motion.markers());
    for k in 0..motion.markers() {
        let traj = &mut motion.positions[k * frames..(k + 1) * frames];
        let (filled, empty) = fill_trajectory(traj);
        reports.push(GapReport {
            label: motion.labels[k].clone(),
            filled,
            empty,
        });
    }
    reports
}

fn is_missing(p: &[f64; 3]) -> bool {
    p.iter().any(|c| !c.is_finite())
}

/// Fills one trajectory; returns (samples filled, whether it had no valid sample).
pub fn fill_trajectory(traj: &mut [[f64; 3]]) -> (usize, bool) {
    let Some(first) = traj.iter().position(|p| !is_missing(p)) else {
        return (0, !traj.is_empty());
    };
    let mut filled = 0;
    for i in 0..first {
        traj[i] = traj[first];
        filled += 1;
    }
    let mut prev = first;
    let mut i = first + 1;
    while i < traj.len() {
        if is_missing(&traj[i]) {
            let next = (i..traj.len()).find(|&j| !is_missing(&traj[j]));
            match next {
                Some(n) => {
                    let (a, b) = (traj[prev], traj[n]);
                    let span = (n - prev) as f64;
                    for (j, slot) in traj.iter_mut().enumerate().take(n).skip(i) {
                        let w = (j - prev) as f64 / span;
                        *slot = [
                            a[0] + (b[0] - a[0]) * w,
                            a[1] + (b[1] - a[1]) * w,
                            a[2] + (b[2] - a[2]) * w,
                        ];
                        filled += 1;
                    }
                    prev = n;
                    i = n + 1;
                }
                None => {
                    let last = traj[prev];
                    for slot in &mut traj[i..] {
                        *slot = last;
                        filled += 1;
                    }
                    break;
                }
            }
        } else {
            prev = i;
            i += 1;
        }
    }
    (filled, false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_inner_gap_and_holds_ends() {
        let n = f64::NAN;
        let mut t = vec![
            [n, n, n],
            [1.0, 0.0, 0.0],
            [n, n, n],
            [n, n, n],
            [4.0, 3.0, 0.0],
            [n, 0.0, 0.0],
        ];
        let (filled, empty) = fill_trajectory(&mut t);
        assert_eq!((filled, empty), (4, false));
        assert_eq!(t[0], [1.0, 0.0, 0.0]);
        assert_eq!(t[2], [2.0, 1.0, 0.0]);
        assert_eq!(t[3], [3.0, 2.0, 0.0]);
        assert_eq!(t[5], [4.0, 3.0, 0.0]);
    }

    #[test]
    fn all_missing_is_reported_empty() {
        let mut t = vec![[f64::NAN; 3]; 3];
        assert_eq!(fill_trajectory(&mut t), (0, true));
    }
}
