//! [`BridgeRobot`]: a [`Robot`](crate::robot::Robot) served by a driver process on the robot's
//! side (a Franka, WidowX or ROS 2 node) over a line-delimited JSON protocol on TCP.
//! [`protocol`] documents the protocol; [`server`] is a reference server for any `Robot`.

pub mod client;
pub mod protocol;
pub mod server;

pub use client::{BridgeConfig, BridgeRobot};
pub use server::{ServeEnd, serve_connection};
