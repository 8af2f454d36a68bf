//! zm-robot
