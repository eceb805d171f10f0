//! A PTZ head and the ways to drive one: the motor model of the simulated head, camera
//! profiles, VISCA over IP (the protocol, a driver for real cameras and an endpoint that
//! lets VISCA controllers drive the simulated head), and the backend trait the camera
//! process drives them through; and a view's footprint on the pitch ([`ground`]).

pub mod ground;
pub mod guard;
pub mod head;
pub mod profile;
pub mod visca;

pub use head::{AxisLimits, MotorLimits, PtzHead, PtzState};
pub use profile::{CameraProfile, ProfileError};
pub mod backend;
pub mod driver;
pub mod endpoint;
pub mod sim_head;

/// Any port on the unspecified address of `addr`'s family: where a socket that talks to
/// `addr` binds.
pub(crate) fn any_port_beside(addr: std::net::SocketAddr) -> std::net::SocketAddr {
    match addr {
        std::net::SocketAddr::V4(_) => (std::net::Ipv4Addr::UNSPECIFIED, 0).into(),
        std::net::SocketAddr::V6(_) => (std::net::Ipv6Addr::UNSPECIFIED, 0).into(),
    }
}
