//! aigen-model
