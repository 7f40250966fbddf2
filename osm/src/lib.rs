//! # loci-osm
//!
//! Turns an OpenStreetMap `.osm.pbf` file into a [`loci_core::LandmarkMap`].
//!
//! Key design decision: **one parallel pass over the file's blobs, then a sequential
//! assembly**. Each blob is decoded and reduced on a rayon worker to plain records (node
//! coordinates, candidate landmark nodes, ways with their node references, multipolygon
//! relations with their members); the records are then merged and assembled (coordinates
//! resolved, rings joined, holes assigned, tags pruned, geometry projected) without touching
//! the file again. Assembly is pure functions over records ([`assemble`]), so it is tested on
//! hand-made element fixtures.
//!
//! Selection follows docs/method.md: an element is a landmark when it has one of the primary
//! keys; its tags are pruned to the 108-key vocabulary and it is dropped when nothing is left;
//! a node becomes a point, a way a polygon when closed with at least four coordinates (else
//! a polyline), a multipolygon relation polygons with holes; a way or relation is kept when
//! any vertex lies in the region, a node when it lies in the region.

pub mod assemble;
mod error;
mod read;

pub use assemble::{AssemblyStats, RawNode, RawRelation, RawWay, Records};
pub use error::OsmError;
pub use read::{
    BuildOptions, BuildReport, ExtentFrom, MAX_BUILD_SIDE_M, build_map, metric_extent, read_records,
};
