//! The director: which camera is on air, cut the way a match director cuts.
//!
//! A hidden semi-Markov model. Its states are the cameras; each shot lasts a time drawn from
//! the lengths seen of that camera's shots, and at a cut the next camera is drawn from the
//! transitions seen from the one on air, given where the ball is along the pitch. Play
//! entering a penalty area can end a shot early: the cut there is the one seen more often
//! than not at an entry. All are fitted by counting where the states are seen
//! ([`DirectorModel::learn`]): the simulator's director's cut, and the real shot lengths of a
//! broadcast ([`broadcast`]).

pub mod broadcast;
pub mod config;
pub mod game;
pub mod live;
pub mod model;
pub mod programme;
pub mod score;

pub use game::{AREAS, AreaWatch, LEFT_AREA, ZONES, area_of, zone_of};
pub use model::{
    AREA_CUT_WINDOW_S, AreaCuts, DirectorModel, Labelled, ModelError, Profile, Provenance,
};
pub use programme::{Director, OnAir, Why};
