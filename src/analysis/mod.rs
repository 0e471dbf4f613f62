//! `analysis`: recording what agents see, say and do, and (issue 5) the projections and
//! clusters of their communication vectors.

pub mod record;
