//! The bench repeated (`--repeat N`): the chain floor, the raw iceoryx2
//! chain and the stack again, in turns, so that the stack's ratios to its
//! floors are set against what the host's noise does to them between
//! rounds of one sitting.
//!
//! Round 1 is the bench's main measurement (chain floor, raw chain, stack,
//! in that order). Round `r ≥ 2` runs the three again into
//! `repeat-rR/{chain-floor,raw,stack}`: the stack first in even rounds, last
//! in odd ones, so that a drift of the host over the sitting weighs on the
//! stack and its floors alike. Each round's ratios (stack ÷ chain floor,
//! stack ÷ raw chain, at p50 and p99) are of that round's three runs; the
//! medians over the rounds and their ranges are the sitting's figures.

use serde::Serialize;

use crate::ab::{median_of as median, P50P99};

/// The order of the three runs of `round` (module docs).
pub fn order(round: u32) -> [Chain; 3] {
    if round.is_multiple_of(2) {
        [Chain::Stack, Chain::Raw, Chain::Floor]
    } else {
        [Chain::Floor, Chain::Raw, Chain::Stack]
    }
}

/// One of the three chains a round runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Chain {
    /// The five processes relaying by futex (`chain_floor_us`).
    Floor,
    /// The raw iceoryx2 chain (`raw_chain_latency_us`).
    Raw,
    /// The stack.
    Stack,
}

impl Chain {
    /// Its directory in a round's.
    pub fn dir_name(self) -> &'static str {
        match self {
            Chain::Floor => "chain-floor",
            Chain::Raw => "raw",
            Chain::Stack => "stack",
        }
    }
}

/// One round's figures (µs; ratios without unit).
#[derive(Debug, Clone, Serialize)]
pub struct RepeatRound {
    /// The round (from 1).
    pub round: u32,
    /// Its directory under the bench's ("" for round 1: the bench's own).
    pub dir: String,
    pub e2e_us: Option<P50P99>,
    pub raw_chain_us: Option<P50P99>,
    pub chain_floor_us: Option<P50P99>,
    /// Stack ÷ chain floor.
    pub floor_ratio: Option<P50P99>,
    /// Stack ÷ raw chain.
    pub overhead_ratio: Option<P50P99>,
    pub deadline_misses: u64,
    pub raw_chain_deadline_misses: Option<u64>,
}

impl RepeatRound {
    /// The round of these runs' figures; the ratios where both are known
    /// and the divisor is positive.
    pub fn of(
        (round, dir): (u32, String),
        [e2e, raw, floor]: [Option<P50P99>; 3],
        (deadline_misses, raw_chain_deadline_misses): (u64, Option<u64>),
    ) -> Self {
        RepeatRound {
            round,
            dir,
            e2e_us: e2e,
            raw_chain_us: raw,
            chain_floor_us: floor,
            floor_ratio: ratio(e2e, floor),
            overhead_ratio: ratio(e2e, raw),
            deadline_misses,
            raw_chain_deadline_misses,
        }
    }
}

fn ratio(a: Option<P50P99>, b: Option<P50P99>) -> Option<P50P99> {
    let (a, b) = (a?, b?);
    (b.p50 > 0.0 && b.p99 > 0.0).then(|| P50P99 {
        p50: a.p50 / b.p50,
        p99: a.p99 / b.p99,
    })
}

/// The smallest and the largest of one figure over the rounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Range {
    pub min: f64,
    pub max: f64,
}

/// A ratio over the rounds: its median and range, at p50 and p99.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RatioOverRounds {
    pub median: P50P99,
    pub range_p50: Range,
    pub range_p99: Range,
}

/// What the rounds say (module docs).
#[derive(Debug, Clone, Serialize)]
pub struct Repeats {
    pub rounds: u32,
    /// Every round, in the order run.
    pub runs: Vec<RepeatRound>,
    /// Stack ÷ chain floor over the rounds that have it.
    pub floor_ratio: Option<RatioOverRounds>,
    /// Stack ÷ raw chain over the rounds that have it.
    pub overhead_ratio: Option<RatioOverRounds>,
    /// Rounds whose stack ÷ raw chain p50 is ≤ 1.2.
    pub rounds_overhead_p50_within_1_2x: u32,
    /// Rounds whose stack ÷ chain floor is ≤ 3 at p50 and at p99.
    pub rounds_floor_within_3x: u32,
}

impl Repeats {
    /// The figures of `runs`.
    pub fn of(runs: Vec<RepeatRound>) -> Self {
        let over = |f: fn(&RepeatRound) -> Option<P50P99>| -> Option<RatioOverRounds> {
            let v: Vec<P50P99> = runs.iter().filter_map(f).collect();
            let p50: Vec<f64> = v.iter().map(|x| x.p50).collect();
            let p99: Vec<f64> = v.iter().map(|x| x.p99).collect();
            Some(RatioOverRounds {
                median: P50P99 {
                    p50: median(&p50)?,
                    p99: median(&p99)?,
                },
                range_p50: range(&p50)?,
                range_p99: range(&p99)?,
            })
        };
        let count =
            |ok: &dyn Fn(&RepeatRound) -> bool| runs.iter().filter(|r| ok(r)).count() as u32;
        Repeats {
            rounds: runs.len() as u32,
            floor_ratio: over(|r| r.floor_ratio),
            overhead_ratio: over(|r| r.overhead_ratio),
            rounds_overhead_p50_within_1_2x: count(&|r| {
                r.overhead_ratio.is_some_and(|x| x.p50 <= 1.2)
            }),
            rounds_floor_within_3x: count(&|r| {
                r.floor_ratio.is_some_and(|x| x.p50 <= 3.0 && x.p99 <= 3.0)
            }),
            runs,
        }
    }
}

fn range(x: &[f64]) -> Option<Range> {
    let min = x.iter().copied().reduce(f64::min)?;
    let max = x.iter().copied().reduce(f64::max)?;
    Some(Range { min, max })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(p50: f64, p99: f64) -> Option<P50P99> {
        Some(P50P99 { p50, p99 })
    }

    fn round(
        r: u32,
        e2e: Option<P50P99>,
        raw: Option<P50P99>,
        floor: Option<P50P99>,
    ) -> RepeatRound {
        RepeatRound::of((r, String::new()), [e2e, raw, floor], (0, Some(0)))
    }

    #[test]
    fn the_ratios_are_of_each_round_and_their_medians_over_the_rounds() {
        let r = Repeats::of(vec![
            round(1, p(120.0, 300.0), p(100.0, 200.0), p(40.0, 100.0)),
            round(2, p(90.0, 240.0), p(80.0, 200.0), p(30.0, 60.0)),
            round(3, p(110.0, 220.0), p(100.0, 200.0), p(50.0, 100.0)),
        ]);
        let o = r.overhead_ratio.unwrap();
        // 1.2, 1.125, 1.1 at p50; 1.5, 1.2, 1.1 at p99
        assert!((o.median.p50 - 1.125).abs() < 1e-12, "{o:?}");
        assert!((o.median.p99 - 1.2).abs() < 1e-12, "{o:?}");
        assert_eq!((o.range_p50.min, o.range_p50.max), (1.1, 1.2));
        let f = r.floor_ratio.unwrap();
        // 3.0, 3.0, 2.2 at p50; 3.0, 4.0, 2.2 at p99
        assert!((f.median.p50 - 3.0).abs() < 1e-12 && (f.median.p99 - 3.0).abs() < 1e-12);
        assert_eq!(r.rounds_overhead_p50_within_1_2x, 3);
        assert_eq!(r.rounds_floor_within_3x, 2);
        assert_eq!(r.rounds, 3);
    }

    #[test]
    fn a_round_without_a_figure_is_left_out_of_that_ratio() {
        let r = Repeats::of(vec![
            round(1, p(120.0, 300.0), None, p(40.0, 100.0)),
            round(2, p(100.0, 200.0), p(80.0, 160.0), p(0.0, 0.0)),
        ]);
        let o = r.overhead_ratio.unwrap();
        assert_eq!(o.median.p50, 1.25);
        assert_eq!(
            o.range_p50,
            Range {
                min: 1.25,
                max: 1.25
            }
        );
        // the second round's floor measured nothing: no ratio to it
        assert_eq!(r.runs[1].floor_ratio.map(|x| x.p50), None);
        assert_eq!(r.floor_ratio.unwrap().median.p50, 3.0);
        assert!(Repeats::of(Vec::new()).overhead_ratio.is_none());
    }

    #[test]
    fn the_stack_runs_first_in_even_rounds_and_last_in_odd_ones() {
        assert_eq!(order(1)[2], Chain::Stack);
        assert_eq!(order(2)[0], Chain::Stack);
        assert_eq!(order(3), order(1));
        for r in 1..5 {
            let mut names: Vec<&str> = order(r).iter().map(|c| c.dir_name()).collect();
            names.sort_unstable();
            assert_eq!(names, ["chain-floor", "raw", "stack"]);
        }
    }
}
