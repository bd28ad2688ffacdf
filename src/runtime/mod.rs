//! What the process gives every component of the data path, below them all: the one stop
//! signal they obey ([`Shutdown`]), the one zenoh session that sources and sinks share
//! ([`zenoh_session`]), and the SIMD level its kernels run at ([`simd`]).

mod shutdown;
pub mod simd;
#[cfg(feature = "zenoh")]
pub mod zenoh_session;

pub use shutdown::Shutdown;
