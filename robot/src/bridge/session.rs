//! [`SessionRobot`]: which robot a [`BridgeListener`](super::BridgeListener) hands each
//! authenticated client, and so what a stop left behind by an earlier client means to a later one.
//!
//! A stop latches for the rest of the connection it happened on, whatever the robot: a stop is
//! never cleared behind the back of the client that caused it or saw it. What the next client
//! finds depends on the robot:
//!
//! - [`SharedRobot`]: one robot for every session. A robot whose stop latches (a real arm) stays
//!   stopped for later clients, each move refused with the stop's reason, until its operator
//!   clears it on the arm: a bridge client must not be able to undo a safety stop.
//! - [`FreshEachSession`]: a simulator restored to its starting state for each authenticated
//!   session, so every client gets a new episode of the same trial. A simulator has no operator
//!   to clear a stop, and its stop guards nothing once its session is over.

use crate::robot::Robot;

/// The robot each authenticated session drives.
pub trait SessionRobot {
    /// The robot for a client that has just authenticated, before its first request. Never
    /// called for a client that has not: an unauthenticated client must not touch the robot.
    fn begin_session(&mut self) -> &mut dyn Robot;
    /// The robot the current (or last) session drove, to stop it when the session ends.
    fn current(&mut self) -> &mut dyn Robot;
}

/// The same robot for every session: its stop outlives the session that caused it.
pub struct SharedRobot<'a>(pub &'a mut dyn Robot);

impl SessionRobot for SharedRobot<'_> {
    fn begin_session(&mut self) -> &mut dyn Robot {
        self.0
    }

    fn current(&mut self) -> &mut dyn Robot {
        self.0
    }
}

/// A simulated robot restored to a copy of its starting state at the start of each
/// authenticated session: a stop latches for the rest of its session only.
#[derive(Debug, Clone)]
pub struct FreshEachSession<R> {
    start: R,
    current: R,
}

impl<R: Robot + Clone> FreshEachSession<R> {
    /// Every session starts from `start` as it is now.
    pub fn new(start: R) -> Self {
        Self {
            current: start.clone(),
            start,
        }
    }

    /// The robot as the current (or last) session left it.
    pub fn robot(&self) -> &R {
        &self.current
    }
}

impl<R: Robot + Clone> SessionRobot for FreshEachSession<R> {
    fn begin_session(&mut self) -> &mut dyn Robot {
        self.current = self.start.clone();
        &mut self.current
    }

    fn current(&mut self) -> &mut dyn Robot {
        &mut self.current
    }
}
