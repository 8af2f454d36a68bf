//! zm-model
