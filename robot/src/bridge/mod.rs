//! [`BridgeRobot`]: a [`Robot`](crate::robot::Robot) served by a driver process on the robot's
//! side (a Franka, WidowX or ROS 2 node) over a line-delimited JSON protocol on TCP.
//! [`protocol`] documents the protocol; [`server`] is a reference server for any `Robot` on one
//! connection, and [`listener`] binds an address and serves one client at a time with it
//! (`zm-robot bridge-serve`); [`session`] decides which robot each client gets, and so whether
//! an earlier client's stop is still in force.

pub mod client;
pub mod listener;
pub mod protocol;
pub mod server;
pub mod session;

pub use client::{BridgeConfig, BridgeRobot};
pub use listener::{
    BUSY_MESSAGE, BridgeListener, DEFAULT_PORT, ListenError, ListenEvent, ShutdownHandle,
};
pub use server::{MAX_LINE, MAX_MOTION_S, ServeConfig, ServeEnd, serve_connection};
pub use session::{FreshEachSession, SessionRobot, SharedRobot};
