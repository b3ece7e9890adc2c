//! The stochastic model (MODEL.md §6): analytic partial derivatives of the laser point with
//! respect to the 8 observations and 9 calibration parameters, covariance propagation, its
//! rotation into the output CRS's axes, and the precision pre-analysis (MODEL.md §7).

pub mod jacobian;
pub mod propagate;
pub mod precision;

pub use jacobian::{Jacobian, OBSERVATIONS, PARAMETERS, jacobian};
pub use propagate::{
    ObservationSigmas, ParameterCovariance, PointSigma, THU_FACTOR, TVU_FACTOR, covariance_ned,
    point_sigma,
};
