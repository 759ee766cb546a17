//! Local geometric descriptors: the 3DMatch network on TDF patches and the
//! hand-crafted baselines (FPFH, spin images), behind one interface.

pub mod data;
pub mod handcrafted;
pub mod metric;
pub mod tdf;
