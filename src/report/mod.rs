//! What people look at: SVG plots and the self-contained 3-D viewer of a results folder.

pub mod folder;
pub mod plots;
pub mod viewer;
