//! What the process gives every component of the data path, below them all: the one stop
//! signal they obey ([`Shutdown`]) and the one zenoh session that sources and sinks
//! share ([`zenoh_session`]).

mod shutdown;
#[cfg(feature = "zenoh")]
pub mod zenoh_session;

pub use shutdown::Shutdown;
