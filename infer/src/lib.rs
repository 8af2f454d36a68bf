//! zm-infer
