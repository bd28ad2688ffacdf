//! What happens to events, in order: the [`ring`] buffer, the [`slicer`]'s windows, the
//! [`queue`] to inference, the [`infer`] workers, the [`track`]er (the points it
//! [`carry`]s on, the [`given`] points it places, its [`track_config`]) — and [`chain`],
//! the one encode → infer → track path that `run`, `replay`, `demo` and `eval` all call;
//! each frame's [`timing`] by stage on the way.

pub mod carry;
pub mod chain;
pub mod given;
pub mod infer;
pub mod queue;
pub mod ring;
pub mod slicer;
pub mod timing;
pub mod track;
pub mod track_config;
