//! The strip focus (python/troughscan/focus): the foot points of its orthogonal parabola fit
//! ([`parabola`]) and the heavy pass of its uncertainty budget ([`budget`]).

pub mod budget;
pub mod parabola;
