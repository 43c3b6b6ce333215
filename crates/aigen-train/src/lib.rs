//! aigen-train
