//! aigen-metrics
