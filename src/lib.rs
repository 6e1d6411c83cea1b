//! leafhil: a real-time hardware-in-the-loop emulator of truck leaf-spring suspensions.
//!
//! Rooms: [`model`] (pure physics), [`config`] (files into models), [`cli`] (the commands).

pub mod can;
pub mod cli;
pub mod config;
pub mod model;
pub mod replay;
pub mod rt;
