//! What other threads ask of the loop while it runs: a tunable's new value, a rebuilt model.
//! Each travels over a bounded channel the loop only `try_recv`s at a cycle boundary, so a
//! request never blocks it. Fault injection has its own commands ([`super::fault`]).

/// A live-tuning change for the loop to apply at its next cycle boundary (the console
/// validated it against the model's ranges; the model checks again).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TuneRequest {
    /// Index into the model's [`crate::model::Model::tunables`].
    pub index: usize,
    /// The new value, in the tunable's unit.
    pub value: f64,
    /// Who asked: [`WHO`] index.
    pub who: u8,
}

/// Who changed a tunable or injected a fault, by [`TuneRequest::who`].
pub const WHO: [&str; 4] = ["api", "page", "cli", "scenario"];

/// The changes a cycle takes at most (more wait for the next): a bound on the loop's work.
pub(crate) const TUNES_PER_CYCLE: usize = 8;

/// The hand-over of changes into the loop: bounded, the loop only ever `try_recv`s (crossbeam's
/// array channel: no lock on that side).
pub fn tune_channel() -> (
    crossbeam_channel::Sender<TuneRequest>,
    crossbeam_channel::Receiver<TuneRequest>,
) {
    crossbeam_channel::bounded(64)
}

/// A model rebuilt off the loop (a geometry change) for the loop to take at a cycle boundary:
/// it must have the running model's ports, in order, and its step. `id` names it in the
/// record (`model_<id>.toml`).
pub struct ModelSwap {
    /// The rebuilt model.
    pub model: Box<dyn crate::model::Model>,
    /// Its number in the record.
    pub id: u32,
    /// Who asked: [`WHO`] index.
    pub who: u8,
}

/// The console's end of the model hand-over.
pub type SwapSender = crossbeam_channel::Sender<ModelSwap>;
/// The loop's end of the model hand-over.
pub type SwapReceiver = crossbeam_channel::Receiver<ModelSwap>;
/// Models the loop let go, to be dropped off it.
pub type RetiredSender = crossbeam_channel::Sender<Box<dyn crate::model::Model>>;
/// Where retired models arrive, to be dropped off the loop.
pub type RetiredReceiver = crossbeam_channel::Receiver<Box<dyn crate::model::Model>>;

/// The hand-over of rebuilt models into the loop, and of the models it let go back out (so
/// that the loop never frees one: the receiver drops them on its own thread).
pub fn swap_channels() -> ((SwapSender, SwapReceiver), (RetiredSender, RetiredReceiver)) {
    (crossbeam_channel::bounded(1), crossbeam_channel::bounded(4))
}
