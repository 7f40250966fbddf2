//! # loci-core
//!
//! The data model every other LOCI-rs crate speaks: OSM-style tags pruned to the
//! classifier's 108-key vocabulary ([`tags`]), the local metric frame ([`frame`]), landmark
//! geometry ([`geometry`]), landmark maps and their versioned file format ([`map`]), the
//! filter's cell grid and the overhead patch grid ([`grid`]), and the four core traits
//! ([`Extractor`], [`Matcher`], [`Expert`], [`Filter`]).
//!
//! Key design decision: **everything is in one local metric frame** (metres, x east, y
//! north; a transverse Mercator projection with its origin at the map centre). Geographic
//! coordinates appear only at the edges (OSM input, patch-centre lists, user trajectories,
//! output files), so geometry, patches, cells and filters never deal with degrees.
//!
//! This crate does no I/O except reading and writing its own files, and it has no
//! knowledge of OSM files, learned models or any particular expert.

pub mod annotations;
pub mod error;
pub mod farfield;
pub mod fastmath;
pub mod frame;
pub mod geometry;
pub mod grid;
pub mod hash;
pub mod install;
pub mod io;
pub mod map;
pub mod memory;
pub mod motion;
pub mod pairs;
pub mod tags;
pub mod traits;

pub use annotations::{AnnotationRecord, AnnotationSet, WrittenAnnotation};
pub use error::{ComponentError, FilterError, GridError, MapFileError, ValueError};
pub use frame::{GeoBox, LatLon, LocalFrame, PointM, VectorM};
pub use geometry::{Geometry, GeometryKind, Polygon, RectM};
pub use grid::{CellGrid, CellPatchMap, Csr, PatchGrid, PatchLandmarks, PatchLayout};
pub use map::{Landmark, LandmarkInput, LandmarkMap, MapCounts, OsmKind, OsmRef};
pub use tags::{Tag, TagBundle, VOCABULARY};
pub use traits::{
    Annotation, BundleMatch, Confidence, Estimate, Evidence, Expert, Extractor, Filter, HISTORY_M,
    Matcher, Observation, Panorama, PastPanorama, SightRange, check_patch_output,
    normalize_bearing_deg,
};
