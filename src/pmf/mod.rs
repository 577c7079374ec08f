//! The grid point-mass filter. (Being written.)
