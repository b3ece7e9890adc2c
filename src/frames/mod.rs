//! Reference frames of MODEL.md §1: elementary rotations and the three rotation chains,
//! WGS84 geodetic ↔ ECEF, local east-north-up, and the UTM projection.

mod geodetic;
pub mod local_utm;
mod rotation;
pub mod utm;

pub use geodetic::{
    WGS84_A, WGS84_E2, WGS84_F, ecef_to_enu_rotation, ecef_to_geodetic, geodetic_to_ecef,
    radii_of_curvature,
};
pub use rotation::{
    Mat3, Vec3, lgf_to_ecef_from_trig, r_ibf_to_lgf, r_lgf_to_ecef, r_sbf_to_ibf, rot_x, rot_x_t,
    rot_y, rot_y_t, rot_z, rot_z_t,
};
