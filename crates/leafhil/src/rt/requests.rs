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

/// Who changed a tunable or injected a fault, by [`TuneRequest::who`]; new sources go at the
/// end (records carry the index).
pub const WHO: [&str; 5] = ["api", "page", "cli", "scenario", "xcp"];

/// [`WHO`] index of an XCP master's download.
pub(crate) const WHO_XCP: u8 = 4;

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
pub(crate) type SwapSender = crossbeam_channel::Sender<ModelSwap>;
/// The loop's end of the model hand-over.
pub type SwapReceiver = crossbeam_channel::Receiver<ModelSwap>;
/// Models the loop let go, to be dropped off it.
pub type RetiredSender = crossbeam_channel::Sender<Box<dyn crate::model::Model>>;
/// Where retired models arrive, to be dropped off the loop.
pub(crate) type RetiredReceiver = crossbeam_channel::Receiver<Box<dyn crate::model::Model>>;

/// The hand-over of rebuilt models into the loop, and of the models it let go back out (so
/// that the loop never frees one: the receiver drops them on its own thread).
pub fn swap_channels() -> ((SwapSender, SwapReceiver), (RetiredSender, RetiredReceiver)) {
    (crossbeam_channel::bounded(1), crossbeam_channel::bounded(4))
}

/// Why a tuning request was refused before it reached the loop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TuneRefused {
    /// The model has no tunable of that index.
    #[error("no tunable #{index}; this model has {count}")]
    NoSuch {
        /// The index asked for.
        index: usize,
        /// How many tunables the model has.
        count: usize,
    },
    /// Not a finite number within the tunable's range.
    #[error("`{name}` = {value}: must be within {min}…{max} {unit}")]
    OutOfRange {
        /// The tunable.
        name: String,
        /// The value asked for.
        value: f64,
        /// Its smallest value.
        min: f64,
        /// Its largest value.
        max: f64,
        /// Its unit.
        unit: &'static str,
    },
    /// The channel into the loop is full (64 changes waiting for a cycle boundary): try again.
    #[error("the loop has changes waiting: try again")]
    Busy,
}

/// The off-loop side of live tuning, shared by every client that may change a tunable (the
/// console, an XCP master): one range check, one channel into the loop, one view of the
/// values asked for. Cloning shares it.
#[derive(Clone)]
pub struct Tuner {
    inner: std::sync::Arc<TunerInner>,
}

struct TunerInner {
    tx: crossbeam_channel::Sender<TuneRequest>,
    tunables: Vec<crate::model::Tunable>,
    values: std::sync::Mutex<Vec<f64>>,
    accepted: std::sync::atomic::AtomicU64,
}

impl Tuner {
    /// A tuner over the model's `tunables` (their values as built) sending into `tx`.
    pub fn new(
        tx: crossbeam_channel::Sender<TuneRequest>,
        tunables: Vec<crate::model::Tunable>,
    ) -> Self {
        let values = tunables.iter().map(|t| t.value).collect();
        Self {
            inner: std::sync::Arc::new(TunerInner {
                tx,
                tunables,
                values: std::sync::Mutex::new(values),
                accepted: std::sync::atomic::AtomicU64::new(0),
            }),
        }
    }

    /// The model's tunables as built (names, units, ranges, first values).
    pub fn tunables(&self) -> &[crate::model::Tunable] {
        &self.inner.tunables
    }

    /// The index of the tunable `name`.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.inner.tunables.iter().position(|t| t.name == name)
    }

    /// Every tunable's value as last asked for (by any client), in tunable order.
    pub fn values(&self) -> Vec<f64> {
        self.lock().clone()
    }

    /// Tunable `index`'s value as last asked for.
    pub fn value(&self, index: usize) -> Option<f64> {
        self.lock().get(index).copied()
    }

    /// Requests handed to the loop so far.
    pub fn accepted(&self) -> u64 {
        self.inner
            .accepted
            .load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Checks `value` against tunable `index`'s range and hands it to the loop (applied at its
    /// next cycle boundary, an event in the record under `who`); returns the value it replaces.
    /// A refused request changes nothing.
    pub fn set(&self, index: usize, value: f64, who: u8) -> Result<f64, TuneRefused> {
        let count = self.inner.tunables.len();
        let t = self
            .inner
            .tunables
            .get(index)
            .ok_or(TuneRefused::NoSuch { index, count })?;
        if !(value.is_finite() && value >= t.min && value <= t.max) {
            return Err(TuneRefused::OutOfRange {
                name: t.name.clone(),
                value,
                min: t.min,
                max: t.max,
                unit: t.unit,
            });
        }
        // Under the lock: two clients' changes reach the loop in the order their values do.
        let mut values = self.lock();
        self.inner
            .tx
            .try_send(TuneRequest { index, value, who })
            .map_err(|_| TuneRefused::Busy)?;
        self.inner
            .accepted
            .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        Ok(std::mem::replace(&mut values[index], value))
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<f64>> {
        self.inner.values.lock().unwrap_or_else(|p| p.into_inner())
    }
}
