//! zm-train
