//! Turning a band's sums into the exported cells of the global grid
//! ([`finish`]): NaN where unobserved, probabilities from log-odds, means
//! from weighted sums.

use std::ops::Range;

use super::Fuse;
use super::place::Sums;
use super::stitch::StitchedLayer;

/// Sets the cells `span` of layer `l` unobserved.
pub(super) fn unobserved(l: &mut StitchedLayer, span: Range<usize>) {
    l.value[span.clone()].fill(f32::NAN);
    if !l.count.is_empty() {
        l.count[span.clone()].fill(0);
        l.last_s[span].fill(f32::NAN);
    }
}

/// Turns the sums of row `r`'s columns `cols` into layer `l`'s exported
/// cells: NaN where unobserved, probabilities from log-odds, means from
/// weighted sums; with `keep`, the observations and times too. Eight
/// cells at a time where the CPU has AVX2 (the build's baseline has only
/// SSE2's four; the same arithmetic, so the same bits): the log-odds'
/// finish was a fifth of a foggy mission's whole re-stitch.
pub(super) fn finish(
    fuse: Fuse,
    keep: bool,
    sums: &Sums,
    r: usize,
    cols: Range<usize>,
    l: &mut StitchedLayer,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        unsafe { finish_avx2(fuse, keep, sums, r, cols, l) };
        return;
    }
    finish_any(fuse, keep, sums, r, cols, l);
}

/// [`finish_any`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn finish_avx2(
    fuse: Fuse,
    keep: bool,
    sums: &Sums,
    r: usize,
    cols: Range<usize>,
    l: &mut StitchedLayer,
) {
    finish_any(fuse, keep, sums, r, cols, l);
}

/// [`finish`] for any CPU, inlined into each of its callers so that it is
/// compiled for each's features.
#[inline(always)]
fn finish_any(
    fuse: Fuse,
    keep: bool,
    sums: &Sums,
    r: usize,
    cols: Range<usize>,
    l: &mut StitchedLayer,
) {
    let s = sums.span(r, cols.clone());
    let o = r * sums.width + cols.start..r * sums.width + cols.end;
    let (sv, sc) = (&sums.value[s.clone()], &sums.count[s.clone()]);
    let value = l.value[o.clone()].iter_mut().zip(sv.iter().zip(sc));
    // Without a branch: the loops vectorise (the log-odds' with an exp
    // of their own; libm's, a call a cell, was a tenth of a stitch).
    match fuse {
        Fuse::LogOdds => {
            for (v, (&sv, &sc)) in value {
                let p = 1.0 - 1.0 / (1.0 + exp(sv));
                *v = if sc == 0 { f32::NAN } else { p };
            }
        }
        Fuse::Latest => {
            for (v, (&sv, &sc)) in value {
                *v = if sc == 0 { f32::NAN } else { sv };
            }
        }
        Fuse::Mean => {
            for (v, (&sv, &sc)) in value {
                let m = sv / sc as f32;
                *v = if sc == 0 { f32::NAN } else { m };
            }
        }
    }
    if keep && !l.count.is_empty() {
        l.count[o.clone()].copy_from_slice(sc);
        let times = l.last_s[o].iter_mut().zip(&sums.last_s[s]).zip(sc);
        for ((t, &st), &sc) in times {
            *t = if sc == 0 { f32::NAN } else { st };
        }
    }
}

/// e^`x` to a few ulp of libm's (a test bounds it by 4), for `x`
/// clamped to ±87 (e^±87 turns a log-odds into a probability of 0 or 1
/// to f32's precision), in operations that vectorise: Cephes' `expf`
/// (x = n ln 2 + r, |r| ≤ ln 2 / 2, a degree-5 minimax polynomial for
/// e^r, 2^n put in the exponent bits), with n rounded by adding
/// 1.5 × 2²³.
#[inline(always)]
pub(super) fn exp(x: f32) -> f32 {
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 87.0);
    let t = x * std::f32::consts::LOG2_E + ROUND;
    let n = t - ROUND;
    let r = x - n * 0.693_359_4 + n * 2.121_944_4e-4;
    let p = 1.987_569_2e-4;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    // n is the low bits of t's mantissa.
    let n = t.to_bits() as i32 - ROUND.to_bits() as i32;
    e * f32::from_bits(((n + 127) << 23) as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 build of the finish gives the baseline build's bits, for
    /// every rule, over log-odds from saturated to zero, unobserved cells
    /// and odd spans.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_avx2_finish_is_the_baseline_finish() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("skipped: no AVX2 on this CPU");
            return;
        }
        let width = 37;
        let mut sums = Sums::new(2, width);
        for (i, ((v, n), t)) in sums
            .value
            .iter_mut()
            .zip(&mut sums.count)
            .zip(&mut sums.last_s)
            .enumerate()
        {
            *v = (i as f32 - 30.0) * 3.1;
            *n = (i % 4) as u32;
            *t = i as f32 * 0.5;
        }
        for fuse in [Fuse::LogOdds, Fuse::Mean, Fuse::Latest] {
            for keep in [false, true] {
                let layer = || StitchedLayer {
                    value: vec![0.0; 2 * width],
                    count: vec![0; 2 * width],
                    last_s: vec![0.0; 2 * width],
                    ..StitchedLayer::default()
                };
                let (mut a, mut b) = (layer(), layer());
                for (r, cols) in [(0, 0..width), (1, 3..30)] {
                    finish_any(fuse, keep, &sums, r, cols.clone(), &mut a);
                    // SAFETY: the CPU has AVX2, checked above.
                    unsafe { finish_avx2(fuse, keep, &sums, r, cols, &mut b) };
                }
                let bits = |l: &StitchedLayer| {
                    let v = l.value.iter().chain(&l.last_s).map(|x| x.to_bits());
                    (v.collect::<Vec<_>>(), l.count.clone())
                };
                assert_eq!(bits(&a), bits(&b), "{fuse:?}, keep {keep}");
                assert!(a.value.iter().any(|v| v.is_nan()) && a.value.iter().any(|v| *v > 0.0));
            }
        }
    }
}
