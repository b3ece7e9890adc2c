//! Simulation of survey data with known truth.
//!
//! [`flat`] flies a straight level line over the WGS84 ellipsoid itself (a flat ellipsoidal
//! surface): every range is an exact ray–ellipsoid intersection, so the truth is known in
//! closed form. It streams pulses, so strips of any length can be generated.

pub mod flat;
