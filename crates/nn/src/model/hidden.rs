//! When CMFlow(T)'s GRU state starts afresh (SPEC §2.5, §9 item 9, §11), and the state carried
//! from pair to pair under that rule. This is the one place the rule lives: training's
//! validation and the inference runtime ([`crate::infer::SequenceRunner`], which `eval`,
//! `infer` and `viz` use) both carry the state with [`HiddenCarry`], so the temporal model is
//! always scored on mini-clips of the length it was trained on.

use burn::prelude::*;
use cmflow_samples::PairPlace;
use cmflow_supervision::Compat;

use super::ModelKind;

/// When CMFlow(T)'s hidden state restarts from zero, given the pairs in the order they are run.
///
/// - `Compat::Fixed` (the paper's rule): at the first pair, whenever a pair does not continue
///   the previous one (a new clip or a gap in the frames), and after every `every` pairs of an
///   unbroken run, so no state ever spans more than the `every` frames training saw.
/// - `Compat::Official`: after every `every` pairs counted over the whole sequence, clip starts
///   included (the official evaluation's behaviour: the state may leak across a clip boundary
///   for up to `every − 1` pairs).
#[derive(Clone, Debug)]
pub struct HiddenSchedule {
    every: usize,
    compat: Compat,
    since_restart: usize,
    previous: Option<PairPlace>,
}

impl HiddenSchedule {
    /// `every` is the training mini-clip length (5 in the paper); 0 is taken as 1.
    pub fn new(every: usize, compat: Compat) -> Self {
        Self {
            every: every.max(1),
            compat,
            since_restart: 0,
            previous: None,
        }
    }

    /// Call once per pair, in run order: true when the state must start from zero before
    /// `place`.
    pub fn restart_before(&mut self, place: &PairPlace) -> bool {
        let unbroken = self.previous.as_ref().is_some_and(|p| place.continues(p));
        let restart = match self.compat {
            Compat::Fixed => !unbroken || self.since_restart >= self.every,
            Compat::Official => self.previous.is_none() || self.since_restart >= self.every,
        };
        if restart {
            self.since_restart = 0;
        }
        self.since_restart += 1;
        self.previous = Some(place.clone());
        restart
    }
}

/// CMFlow(T)'s GRU state carried over pairs in run order and dropped wherever the
/// [`HiddenSchedule`] restarts it. Models without a state (CMFlow, RaFlow) always get `None`.
#[derive(Clone, Debug)]
pub struct HiddenCarry {
    temporal: bool,
    schedule: HiddenSchedule,
    hidden: Option<Tensor<2>>,
}

impl HiddenCarry {
    /// `clip_len` and `compat` come from the run's training config, so the state spans what
    /// training saw.
    pub fn new(kind: ModelKind, clip_len: usize, compat: Compat) -> Self {
        Self {
            temporal: kind == ModelKind::CmflowT,
            schedule: HiddenSchedule::new(clip_len, compat),
            hidden: None,
        }
    }

    /// The state to feed the pair at `place`, the next in run order: `None` at a restart.
    pub fn take_for(&mut self, place: &PairPlace) -> Option<Tensor<2>> {
        if self.schedule.restart_before(place) || !self.temporal {
            self.hidden = None;
        }
        self.hidden.take()
    }

    /// Keeps the state the network returned for the pair just run.
    pub fn keep(&mut self, hidden: Option<Tensor<2>>) {
        self.hidden = hidden;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn restarts(schedule: &mut HiddenSchedule, places: &[PairPlace]) -> Vec<usize> {
        places
            .iter()
            .enumerate()
            .filter(|(_, p)| schedule.restart_before(p))
            .map(|(i, _)| i)
            .collect()
    }

    /// Clip a: frames 0→1 … 11→12 (12 pairs), clip b: 0→1 … 2→3 (3 pairs), then clip b resumes
    /// after a gap at 5→6, 6→7.
    fn places() -> Vec<PairPlace> {
        let mut v: Vec<PairPlace> = (0..12).map(|f| PairPlace::new("a", f, f + 1)).collect();
        v.extend((0..3).map(|f| PairPlace::new("b", f, f + 1)));
        v.extend((5..7).map(|f| PairPlace::new("b", f, f + 1)));
        v
    }

    #[test]
    fn fixed_restarts_at_clip_starts_gaps_and_every_t_pairs() {
        let mut s = HiddenSchedule::new(5, Compat::Fixed);
        // a: 0, 5, 10; b: 12; the gap: 15.
        assert_eq!(restarts(&mut s, &places()), vec![0, 5, 10, 12, 15]);
    }

    #[test]
    fn official_restarts_every_t_global_pairs() {
        let mut s = HiddenSchedule::new(5, Compat::Official);
        assert_eq!(restarts(&mut s, &places()), vec![0, 5, 10, 15]);
    }

    #[test]
    fn no_run_is_longer_than_t() {
        for t in 1..7 {
            let mut s = HiddenSchedule::new(t, Compat::Fixed);
            let places = places();
            let mut run = 0;
            for p in &places {
                run = if s.restart_before(p) { 1 } else { run + 1 };
                assert!(run <= t, "t = {t}: a run of {run} pairs");
            }
        }
    }

    #[test]
    fn continuation_needs_the_same_clip_and_no_skipped_frame() {
        let p = PairPlace::new("a", 3, 4);
        assert!(PairPlace::new("a", 4, 5).continues(&p));
        assert!(!PairPlace::new("a", 5, 6).continues(&p));
        assert!(!PairPlace::new("b", 4, 5).continues(&p));
    }
}
