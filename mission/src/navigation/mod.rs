//! Navigation (§3.6.1: the paper used ROS move_base): a costmap from the context map with
//! people as obstacles, a global planner over it, and a local controller that solves a QP
//! (clarabel) each control tick.

pub mod costmap;
pub mod global_planner;
pub mod local_controller;
