//! The remaining-time estimate of the Train view's header.

/// Remaining training time, from the progress rate smoothed over updates.
///
/// Over the first [`Eta::SETTLED_S`] training seconds of a session the rate is the progress
/// made since it started over the time taken (and the estimate is flagged as a guess); after
/// that, an exponential average with a [`Eta::TAU_S`] time constant, so one slow update does
/// not swing it while a slower curriculum stage still shows within a minute or so.
#[derive(Clone, Debug, Default)]
pub struct Eta {
    start: Option<(f64, f64)>,
    last: (f64, f64),
    rate: Option<f64>,
    /// Training seconds the rate has been measured over.
    pub measured_s: f64,
}

impl Eta {
    /// Seconds of measurement below which the estimate is shown as a guess.
    pub const SETTLED_S: f64 = 20.0;
    /// Time constant of the smoothing, in training seconds.
    pub const TAU_S: f64 = 30.0;

    /// Feed a running snapshot: `elapsed` training seconds at `progress` (0..1).
    pub fn update(&mut self, elapsed: f64, progress: f64) {
        let Some((e0, p0)) = self.start else {
            self.start = Some((elapsed, progress));
            self.last = (elapsed, progress);
            return;
        };
        let (dt, dp) = (elapsed - self.last.0, progress - self.last.1);
        if dt <= 1e-6 || dp < 0.0 {
            return;
        }
        self.last = (elapsed, progress);
        self.measured_s = elapsed - e0;
        match self.rate {
            Some(r) if self.measured_s >= Self::SETTLED_S => {
                let alpha = 1.0 - (-dt / Self::TAU_S).exp();
                self.rate = Some(r + alpha * (dp / dt - r));
            }
            _ => {
                let r = (progress - p0) / self.measured_s;
                self.rate = (r > 0.0).then_some(r);
            }
        }
    }

    /// (seconds remaining at `progress`, whether it is still a guess).
    pub fn remaining(&self, progress: f64) -> Option<(f64, bool)> {
        let r = self.rate.filter(|r| *r > 0.0)?;
        Some((
            (1.0 - progress).max(0.0) / r,
            self.measured_s < Self::SETTLED_S,
        ))
    }
}
