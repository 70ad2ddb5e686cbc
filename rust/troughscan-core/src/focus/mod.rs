//! The strip focus (python/troughscan/focus): the heavy pass of its uncertainty budget ([`budget`]).

pub mod budget;
