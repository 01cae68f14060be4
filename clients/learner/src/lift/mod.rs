//! Human-robot collaborative lifting (paper 003): the robot reaches for
//! one end of a table as demonstrations of a person's hand taught it, then
//! learns by reinforcement to keep the table level while the person lifts
//! the other end.
//!
//! - [`calibration`]: the motion-capture to robot transform from paired
//!   points (eq. 1 by linear least squares, and the rigid Umeyama
//!   estimate), its residuals, the pairs CSV.
//! - [`frames`]: world, table, robot external and internal frames in the
//!   types; the frame chain of eq. 2 and 10-12, the hand-size offset,
//!   left-to-right mirroring.
//! - [`gmm`]: demonstrations normalised to 100 steps, a GMM over (phase,
//!   position) by EM and GMR (eq. 3-9).
//! - [`qlearn`]: the simulated lift, the binned inclination state, the
//!   hand-step actions, eq. 13's reward and tabular Q-learning (eq. 14)
//!   with guided (Algorithm 1) or random exploration; the known optimal
//!   policy; the learned policy as a controller.
//! - [`continuous`]: beyond the paper, a continuous state and hand step
//!   with a quadratic Q fitted by fitted Q iteration.
//! - [`experiment`]: Fig. 8 over seeds (trials to the optimal policy,
//!   guided against random) and the learned policy in closed loop.
//! - [`reach`]: reach demonstrations, synthetic or read from files (the
//!   demonstration CSV format, in the motion-capture or the table frame),
//!   GMR reproduced for a new table pose through the frame chain (and
//!   mirrored).
//! - [`plot`]: the figures as SVG.
//!
//! Pure: no IPC, no OS (except reading a pairs file and reach
//! demonstration files, and writing plots).

pub mod calibration;
pub mod continuous;
pub mod experiment;
pub mod frames;
pub mod gmm;
pub mod plot;
pub mod qlearn;
pub mod reach;
