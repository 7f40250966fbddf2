//! The filter's cell grid, the overhead patch grid, and the mappings between them and the
//! map's landmarks.
//!
//! * [`CellGrid`]: square cells of `cell_size_m` over the map extent, row-major, row 0 at the
//!   south edge, column 0 at the west edge.
//! * [`PatchGrid`]: square patches of `patch_side_m`, either on a lattice with
//!   `patch_stride_m` (the paper's 50 % overlap) or at explicitly given centres.
//! * [`PatchLandmarks`]: which landmarks each patch holds (exact geometry/footprint
//!   intersection, so a long street belongs to many patches).
//! * [`CellPatchMap`]: which patches cover each cell centre; the observation log-likelihood of
//!   a cell is the maximum over them, and a cell under no patch gets −∞ (docs/method.md).

use crate::error::GridError;
use crate::frame::{LatLon, LocalFrame, PointM};
use crate::geometry::RectM;
use crate::map::LandmarkMap;
use rayon::prelude::*;
use rstar::{AABB, RTree, primitives::GeomWithData};
use std::path::Path;

/// Default patch side, metres: 640 px at Web Mercator zoom 20 at Chicago's latitude
/// (paper §Dataset, "Panoramas and Overhead Data").
pub const DEFAULT_PATCH_SIDE_M: f64 = 73.0;
/// The paper's cell side, metres (§Path Experiment Setup: "~20 m"). The default grid is the
/// reference's instead — a quarter of the patch side on the patch lattice
/// ([`CellGrid::on_patch_lattice`], 18.25 m for 73 m patches); this constant is for callers
/// that want the paper's round number (benchmarks).
pub const PAPER_CELL_SIZE_M: f64 = 20.0;

/// Square cells over a rectangle. Cell `(row, col)` has its centre at
/// `origin + ((col + 0.5)·s, (row + 0.5)·s)`; its flat index is `row · cols + col`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellGrid {
    /// South-west corner of cell (0, 0), metres in the local frame.
    pub origin_m: PointM,
    /// Cell side, metres.
    pub cell_size_m: f64,
    /// Number of columns (west → east).
    pub cols: usize,
    /// Number of rows (south → north).
    pub rows: usize,
}

/// Most cells or patches a grid may have: 2²⁸, 268 M (2.1 GB for one `f64` per cell; a
/// county of 630 km² has 1.9 M cells of 18.25 m). Beyond it a size is refused with the count
/// and the memory it would take before anything is allocated.
pub const MAX_GRID_ELEMENTS: usize = 1 << 28;

fn check_within_extent(extent: &RectM, what: &'static str, size_m: f64) -> Result<(), GridError> {
    if size_m <= extent.width_m().max(extent.height_m()) {
        return Ok(());
    }
    Err(GridError::LargerThanExtent {
        what,
        size_m,
        width_m: extent.width_m(),
        height_m: extent.height_m(),
    })
}

fn check_size(
    extent: &RectM,
    what: &'static str,
    size_m: f64,
    count: f64,
    elements: &'static str,
    bytes_each: f64,
) -> Result<(), GridError> {
    if count.is_finite() && count <= MAX_GRID_ELEMENTS as f64 {
        return Ok(());
    }
    Err(GridError::TooLarge {
        what,
        size_m,
        width_m: extent.width_m(),
        height_m: extent.height_m(),
        count,
        elements,
        limit: MAX_GRID_ELEMENTS,
        bytes_gb: count * bytes_each / 1e9,
    })
}

impl CellGrid {
    /// The smallest grid of `cell_size_m` cells, anchored at the south-west corner, that
    /// covers `extent`.
    pub fn covering(extent: RectM, cell_size_m: f64) -> Result<CellGrid, GridError> {
        if !(cell_size_m.is_finite() && cell_size_m > 0.0) {
            return Err(GridError::BadParameter {
                name: "cell_size_m",
                value: cell_size_m,
            });
        }
        if !(extent.width_m() > 0.0 && extent.height_m() > 0.0) {
            return Err(GridError::EmptyExtent);
        }
        check_within_extent(&extent, "cell_size_m", cell_size_m)?;
        let (cols, rows) = (
            (extent.width_m() / cell_size_m).ceil().max(1.0),
            (extent.height_m() / cell_size_m).ceil().max(1.0),
        );
        check_size(
            &extent,
            "cell_size_m",
            cell_size_m,
            cols * rows,
            "cells",
            8.0,
        )?;
        let (cols, rows) = (cols as usize, rows as usize);
        Ok(CellGrid {
            origin_m: extent.min,
            cell_size_m,
            cols,
            rows,
        })
    }

    /// Cells of a quarter of the patch side on the patch lattice (the reference's grid: 160 px
    /// cells for 640 px patches): the grid starts at the south-west corner of the first
    /// patch and ends at the north-east corner of the last, so every patch covers exactly
    /// 4 × 4 cells and every cell lies under a patch. `None` when `patches` is not a lattice
    /// whose stride is a whole number of quarter sides (explicit centres, odd strides).
    pub fn on_patch_lattice(patches: &PatchGrid) -> Option<CellGrid> {
        let PatchLayout::Lattice {
            first_centre_m,
            stride_m,
            cols,
            rows,
        } = *patches.layout()
        else {
            return None;
        };
        let cell = 0.25 * patches.side_m();
        let per_stride = stride_m / cell;
        if !(per_stride >= 0.5 && (per_stride - per_stride.round()).abs() < 1e-9)
            || cols == 0
            || rows == 0
        {
            return None;
        }
        let per_stride = per_stride.round() as usize;
        let count = |n: usize| (n - 1).saturating_mul(per_stride).saturating_add(4);
        // Too many cells: `None`, so that the caller's covering grid refuses with the count.
        if (count(cols) as f64) * (count(rows) as f64) > MAX_GRID_ELEMENTS as f64 {
            return None;
        }
        Some(CellGrid {
            origin_m: PointM::new(
                first_centre_m.x - 0.5 * patches.side_m(),
                first_centre_m.y - 0.5 * patches.side_m(),
            ),
            cell_size_m: cell,
            cols: count(cols),
            rows: count(rows),
        })
    }

    /// A grid of `cols × rows` cells with its south-west corner at `origin_m`.
    pub fn new(origin_m: PointM, cell_size_m: f64, cols: usize, rows: usize) -> CellGrid {
        CellGrid {
            origin_m,
            cell_size_m,
            cols,
            rows,
        }
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.cols * self.rows
    }

    /// True when the grid has no cell.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The rectangle the cells cover.
    pub fn bounds(&self) -> RectM {
        RectM::new(
            self.origin_m,
            PointM::new(
                self.origin_m.x + self.cols as f64 * self.cell_size_m,
                self.origin_m.y + self.rows as f64 * self.cell_size_m,
            ),
        )
    }

    /// Centre of cell `(row, col)`, metres.
    pub fn centre(&self, row: usize, col: usize) -> PointM {
        PointM::new(
            self.origin_m.x + (col as f64 + 0.5) * self.cell_size_m,
            self.origin_m.y + (row as f64 + 0.5) * self.cell_size_m,
        )
    }

    /// `(row, col)` of the cell containing `point`, or `None` outside the grid.
    pub fn cell_of(&self, point: PointM) -> Option<(usize, usize)> {
        let c = ((point.x - self.origin_m.x) / self.cell_size_m).floor();
        let r = ((point.y - self.origin_m.y) / self.cell_size_m).floor();
        // Written so that NaN (which compares false) is outside too.
        if !(c >= 0.0 && r >= 0.0 && c < self.cols as f64 && r < self.rows as f64) {
            return None;
        }
        Some((r as usize, c as usize))
    }
}

/// How a [`PatchGrid`]'s centres were laid out.
#[derive(Clone, Debug, PartialEq)]
pub enum PatchLayout {
    /// Centres at `first_centre_m + (i·stride, j·stride)`, row-major, `cols × rows`.
    Lattice {
        /// Centre of patch (0, 0), metres.
        first_centre_m: PointM,
        /// Distance between neighbouring centres, metres.
        stride_m: f64,
        /// Patches per row.
        cols: usize,
        /// Number of rows.
        rows: usize,
    },
    /// Centres given explicitly (e.g. VIGOR satellite file names).
    Explicit,
}

/// Square overhead patches (see the module docs).
///
/// Invariant: `side_m > 0`; every centre is finite.
#[derive(Clone, Debug)]
pub struct PatchGrid {
    side_m: f64,
    centres: Vec<PointM>,
    layout: PatchLayout,
    centre_index: Option<RTree<GeomWithData<[f64; 2], u32>>>,
}

impl PatchGrid {
    /// Patches of `side_m` with centres every `stride_m` (default: half the side, the paper's
    /// 50 % overlap) covering `extent`: the first centre is half a side in from the
    /// south-west corner and the last patch reaches or passes the north-east corner.
    /// Errors when the lattice would hold more than [`MAX_GRID_ELEMENTS`] patches.
    pub fn lattice(extent: RectM, side_m: f64, stride_m: f64) -> Result<PatchGrid, GridError> {
        for (name, value) in [("patch_side_m", side_m), ("patch_stride_m", stride_m)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(GridError::BadParameter { name, value });
            }
        }
        if !(extent.width_m() > 0.0 && extent.height_m() > 0.0) {
            return Err(GridError::EmptyExtent);
        }
        check_within_extent(&extent, "patch_side_m", side_m)?;
        check_within_extent(&extent, "patch_stride_m", stride_m)?;
        let count = |len: f64| ((len - side_m) / stride_m).ceil().max(0.0) + 1.0;
        let (cols, rows) = (count(extent.width_m()), count(extent.height_m()));
        check_size(
            &extent,
            "patch_stride_m",
            stride_m,
            cols * rows,
            "patches",
            16.0,
        )?;
        let (cols, rows) = (cols as usize, rows as usize);
        let first = PointM::new(extent.min.x + 0.5 * side_m, extent.min.y + 0.5 * side_m);
        let mut centres = Vec::with_capacity(cols * rows);
        for r in 0..rows {
            for c in 0..cols {
                centres.push(PointM::new(
                    first.x + c as f64 * stride_m,
                    first.y + r as f64 * stride_m,
                ));
            }
        }
        Ok(PatchGrid {
            side_m,
            centres,
            layout: PatchLayout::Lattice {
                first_centre_m: first,
                stride_m,
                cols,
                rows,
            },
            centre_index: None,
        })
    }

    /// Patches of `side_m` at the given centres (metres in the local frame).
    pub fn from_centres(centres: Vec<PointM>, side_m: f64) -> Result<PatchGrid, GridError> {
        if !(side_m.is_finite() && side_m > 0.0) {
            return Err(GridError::BadParameter {
                name: "patch_side_m",
                value: side_m,
            });
        }
        if centres.is_empty() {
            return Err(GridError::NoPatches);
        }
        let index = RTree::bulk_load(
            centres
                .iter()
                .enumerate()
                .map(|(i, c)| GeomWithData::new([c.x, c.y], i as u32))
                .collect(),
        );
        Ok(PatchGrid {
            side_m,
            centres,
            layout: PatchLayout::Explicit,
            centre_index: Some(index),
        })
    }

    /// Patch side, metres.
    pub fn side_m(&self) -> f64 {
        self.side_m
    }

    /// Number of patches.
    pub fn len(&self) -> usize {
        self.centres.len()
    }

    /// True when there is no patch.
    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    /// All patch centres, metres.
    pub fn centres(&self) -> &[PointM] {
        &self.centres
    }

    /// How the centres were laid out.
    pub fn layout(&self) -> &PatchLayout {
        &self.layout
    }

    /// The square footprint of patch `i`.
    pub fn footprint(&self, i: usize) -> RectM {
        RectM::square(self.centres[i], self.side_m)
    }

    /// Calls `f` with every patch whose footprint contains `point` strictly (L∞ distance to
    /// the centre below half the side), in ascending index order for a lattice.
    pub fn for_each_containing(&self, point: PointM, mut f: impl FnMut(u32)) {
        let h = 0.5 * self.side_m;
        match (&self.layout, &self.centre_index) {
            (
                PatchLayout::Lattice {
                    first_centre_m,
                    stride_m,
                    cols,
                    rows,
                },
                _,
            ) => {
                let range = |v: f64, first: f64, n: usize| {
                    let lo = ((v - h - first) / stride_m).floor().max(0.0) as usize;
                    let hi = (((v + h - first) / stride_m).ceil().max(0.0) as usize).min(n);
                    lo..hi
                };
                for r in range(point.y, first_centre_m.y, *rows) {
                    for c in range(point.x, first_centre_m.x, *cols) {
                        let i = r * cols + c;
                        let q = self.centres[i];
                        if (q.x - point.x).abs() < h && (q.y - point.y).abs() < h {
                            f(i as u32);
                        }
                    }
                }
            }
            (PatchLayout::Explicit, Some(index)) => {
                let env =
                    AABB::from_corners([point.x - h, point.y - h], [point.x + h, point.y + h]);
                let mut hits: Vec<u32> = index
                    .locate_in_envelope(&env)
                    .filter(|e| {
                        let q = e.geom();
                        (q[0] - point.x).abs() < h && (q[1] - point.y).abs() < h
                    })
                    .map(|e| e.data)
                    .collect();
                hits.sort_unstable();
                hits.into_iter().for_each(f);
            }
            (PatchLayout::Explicit, None) => {
                for (i, q) in self.centres.iter().enumerate() {
                    if (q.x - point.x).abs() < h && (q.y - point.y).abs() < h {
                        f(i as u32);
                    }
                }
            }
        }
    }

    /// Patch indices whose footprint contains `point` (see
    /// [`PatchGrid::for_each_containing`]).
    pub fn containing(&self, point: PointM) -> Vec<u32> {
        let mut v = Vec::new();
        self.for_each_containing(point, |i| v.push(i));
        v
    }
}

/// A compressed sparse list of lists: `items[offsets[i]..offsets[i + 1]]` belong to entry `i`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Csr {
    offsets: Vec<u32>,
    items: Vec<u32>,
}

impl Csr {
    /// Builds the lists in order.
    pub fn from_lists(lists: impl IntoIterator<Item = Vec<u32>>) -> Csr {
        let mut offsets = vec![0u32];
        let mut items = Vec::new();
        for l in lists {
            items.extend_from_slice(&l);
            offsets.push(items.len() as u32);
        }
        Csr { offsets, items }
    }

    /// The list of entry `i`.
    pub fn get(&self, i: usize) -> &[u32] {
        &self.items[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// Number of entries.
    pub fn len(&self) -> usize {
        self.offsets.len() - 1
    }

    /// True when there is no entry.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Total number of items over all entries.
    pub fn total(&self) -> usize {
        self.items.len()
    }
}

/// Landmark ↔ patch membership by exact intersection of geometry and patch footprint.
#[derive(Clone, Debug)]
pub struct PatchLandmarks {
    /// For each patch, the landmark indices it holds, ascending.
    pub by_patch: Csr,
    /// For each landmark, the patch indices it belongs to, ascending.
    pub by_landmark: Csr,
}

impl PatchLandmarks {
    /// Computes membership for every patch of `patches` against `map`.
    pub fn build(map: &LandmarkMap, patches: &PatchGrid) -> PatchLandmarks {
        let by_patch =
            Csr::from_lists((0..patches.len()).map(|i| map.landmarks_in(&patches.footprint(i))));
        let mut per_landmark: Vec<Vec<u32>> = vec![Vec::new(); map.landmarks().len()];
        for p in 0..by_patch.len() {
            for &l in by_patch.get(p) {
                per_landmark[l as usize].push(p as u32);
            }
        }
        PatchLandmarks {
            by_patch,
            by_landmark: Csr::from_lists(per_landmark),
        }
    }
}

/// The maximum rule on a patch lattice's own cells, from the lattice itself: cell row r lies
/// under the patch rows `lo(r)..=hi(r)` (at most 2 for the default 50 % overlap), so per cell
/// row the maximum over those patch rows is taken per patch column, then spread over the 4
/// cell columns each patch covers — a few sequential passes, no lists, no division per cell,
/// and only one patch row of scratch per worker. Gives exactly the lists' maximum (a test
/// compares them).
fn max_on_lattice(l: &LatticeCells, patch_ll: &[f32], cell_ll: &mut [f32]) {
    let s = l.per_stride.max(1);
    cell_ll
        .par_chunks_mut(l.cols)
        .enumerate()
        .take(l.rows)
        .for_each_init(
            || vec![f32::NEG_INFINITY; l.patch_cols],
            |by_patch_col, (r, out)| {
                // Patch rows p covering cell row r: s·p ≤ r < s·p + 4.
                let lo = (r + 1).saturating_sub(4).div_ceil(s);
                let hi = (r / s).min(l.patch_rows.saturating_sub(1));
                by_patch_col.fill(f32::NEG_INFINITY);
                for pr in lo..=hi {
                    let row = patch_ll
                        .get(pr * l.patch_cols..(pr + 1) * l.patch_cols)
                        .unwrap_or(&[]);
                    for (m, v) in by_patch_col.iter_mut().zip(row) {
                        *m = m.max(*v);
                    }
                }
                if s == 2 {
                    pairs_from_patch_cols(by_patch_col, out);
                    return;
                }
                out.fill(f32::NEG_INFINITY);
                for (pc, &v) in by_patch_col.iter().enumerate() {
                    let first = s * pc;
                    let last = (first + 4).min(out.len());
                    for o in out.iter_mut().take(last).skip(first) {
                        *o = o.max(v);
                    }
                }
            },
        );
}

/// The default lattice (cells of half a stride): cells 2k and 2k + 1 lie under patch columns
/// k − 1 and k alone, so each pair takes max(column k, column k − 1) (−∞ for a column that
/// does not exist). The pairs with both columns run as one branch-free loop over two shifted
/// slices (vectorised); the ends one by one.
fn pairs_from_patch_cols(by_patch_col: &[f32], out: &mut [f32]) {
    let at = |k: usize| by_patch_col.get(k).copied().unwrap_or(f32::NEG_INFINITY);
    let pair_max = |k: usize| at(k).max(k.checked_sub(1).map_or(f32::NEG_INFINITY, at));
    // Pairs 1 .. full have both columns k − 1 and k.
    let full = (out.len() / 2).min(by_patch_col.len());
    if full >= 2 {
        let body = &mut out[2..2 * full];
        for ((pair, &here), &left) in body
            .chunks_exact_mut(2)
            .zip(&by_patch_col[1..full])
            .zip(&by_patch_col[..full - 1])
        {
            let m = here.max(left);
            pair[0] = m;
            pair[1] = m;
        }
    }
    // The ends: pair 0, and every pair from `full` on (one or no column, or an odd cell).
    let done = if full >= 2 { 2 * full } else { 2 };
    let n = out.len();
    for j in (0..2.min(n)).chain(done.min(n)..n) {
        out[j] = pair_max(j / 2);
    }
}

/// Cells per parallel task of [`CellPatchMap::max_to_cells`].
const MAX_CELLS_CHUNK: usize = 1 << 15;

/// For each cell of a [`CellGrid`], the patches whose footprint contains the cell centre.
#[derive(Clone, Debug)]
pub struct CellPatchMap {
    cells: Csr,
    /// One more than the largest patch index in `cells` (0 when empty): the length a
    /// patch log-likelihood slice must have at least.
    patches_needed: usize,
    /// When the cells are the patch lattice's own (`CellGrid::on_patch_lattice`): the
    /// lattice, for a separable maximum.
    lattice: Option<LatticeCells>,
}

/// A patch lattice and its own cell grid: patch (pr, pc) covers cell rows
/// `[s·pr, s·pr + 4)` and columns `[s·pc, s·pc + 4)`, s = cells per stride.
#[derive(Clone, Copy, Debug, PartialEq)]
struct LatticeCells {
    patch_cols: usize,
    patch_rows: usize,
    per_stride: usize,
    cols: usize,
    rows: usize,
}

impl CellPatchMap {
    /// Bytes held (offsets and items).
    pub fn bytes(&self) -> usize {
        4 * (self.cells.offsets.len() + self.cells.items.len())
    }

    /// Builds the mapping; work is proportional to the number of cells.
    pub fn build(grid: &CellGrid, patches: &PatchGrid) -> CellPatchMap {
        let mut offsets = Vec::with_capacity(grid.len() + 1);
        offsets.push(0u32);
        let mut items = Vec::with_capacity(grid.len() * 4);
        for r in 0..grid.rows {
            for c in 0..grid.cols {
                patches.for_each_containing(grid.centre(r, c), |p| items.push(p));
                offsets.push(items.len() as u32);
            }
        }
        let patches_needed = items.iter().max().map_or(0, |&m| m as usize + 1);
        let lattice = match (patches.layout(), CellGrid::on_patch_lattice(patches)) {
            (
                PatchLayout::Lattice {
                    cols,
                    rows,
                    stride_m,
                    ..
                },
                Some(own),
            ) if own == *grid => Some(LatticeCells {
                patch_cols: *cols,
                patch_rows: *rows,
                per_stride: (stride_m / grid.cell_size_m).round() as usize,
                cols: grid.cols,
                rows: grid.rows,
            }),
            _ => None,
        };
        CellPatchMap {
            cells: Csr { offsets, items },
            patches_needed,
            lattice,
        }
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.cells.len()
    }

    /// Patches covering cell `i`.
    pub fn patches_of(&self, cell: usize) -> &[u32] {
        self.cells.get(cell)
    }

    /// Number of cells covered by no patch.
    pub fn uncovered_cells(&self) -> usize {
        (0..self.cells.len())
            .filter(|&i| self.cells.get(i).is_empty())
            .count()
    }

    /// Maps per-patch log-likelihoods to per-cell ones by the maximum rule; cells under no
    /// patch get −∞. `patch_ll.len()` must be the number of patches and `cell_ll.len()` the
    /// number of cells.
    pub fn max_to_cells(&self, patch_ll: &[f32], cell_ll: &mut [f32]) -> Result<(), GridError> {
        if cell_ll.len() != self.cells.len() {
            return Err(GridError::LengthMismatch {
                what: "cell log-likelihood",
                expected: self.cells.len(),
                found: cell_ll.len(),
            });
        }
        if patch_ll.len() < self.patches_needed {
            return Err(GridError::LengthMismatch {
                what: "patch log-likelihood",
                expected: self.patches_needed,
                found: patch_ll.len(),
            });
        }
        if let Some(l) = self.lattice {
            max_on_lattice(&l, patch_ll, cell_ll);
            return Ok(());
        }
        // Every index is below `patches_needed` (checked above), so the indexing below cannot
        // fail; cells are independent, so chunks run in parallel.
        let offsets = &self.cells.offsets;
        let items = &self.cells.items;
        cell_ll
            .par_chunks_mut(MAX_CELLS_CHUNK)
            .enumerate()
            .for_each(|(ci, chunk)| {
                let first = ci * MAX_CELLS_CHUNK;
                for (j, out) in chunk.iter_mut().enumerate() {
                    let i = first + j;
                    let (a, b) = (offsets[i] as usize, offsets[i + 1] as usize);
                    let mut m = f32::NEG_INFINITY;
                    for &p in &items[a..b] {
                        m = m.max(patch_ll[p as usize]);
                    }
                    *out = m;
                }
            });
        Ok(())
    }
}

/// Parses a VIGOR satellite file name `satellite_<lat>_<lon>.png` into its centre.
pub fn parse_vigor_satellite_name(name: &str) -> Option<LatLon> {
    let stem = name.rsplit('/').next()?;
    let stem = stem.strip_prefix("satellite_")?;
    let stem = stem.rsplit_once('.').map_or(stem, |(s, _)| s);
    let (lat, lon) = stem.split_once('_')?;
    let p = LatLon::new(lat.parse().ok()?, lon.parse().ok()?);
    p.is_valid().then_some(p)
}

/// Reads patch centres from a text file: one per line, either a VIGOR satellite file name
/// (`satellite_<lat>_<lon>.png`, any directory prefix) or `lat,lon` in degrees. Blank lines
/// and lines starting with `#` are skipped; a header line `lat,lon` is allowed. A folder is
/// read as a VIGOR satellite folder: the centres of its `satellite_<lat>_<lon>.*` files, in
/// file-name order (the order `loci wag embed` uses for that folder's patches).
pub fn read_patch_centres(path: &Path, frame: &LocalFrame) -> Result<Vec<PointM>, GridError> {
    let io = |source| GridError::Io {
        path: path.to_owned(),
        source,
    };
    if path.is_dir() {
        let mut names = Vec::new();
        for e in std::fs::read_dir(path).map_err(io)? {
            let e = e.map_err(io)?;
            if let Some(n) = e.file_name().to_str() {
                names.push(n.to_owned());
            }
        }
        names.sort();
        let out: Vec<PointM> = names
            .iter()
            .filter_map(|n| parse_vigor_satellite_name(n))
            .map(|p| frame.to_local(p))
            .collect();
        if out.is_empty() {
            return Err(GridError::NoPatches);
        }
        return Ok(out);
    }
    let text = std::fs::read_to_string(path).map_err(io)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.eq_ignore_ascii_case("lat,lon") {
            continue;
        }
        let parsed = parse_vigor_satellite_name(line).or_else(|| {
            let (a, b) = line.split_once(',')?;
            let p = LatLon::new(a.trim().parse().ok()?, b.trim().parse().ok()?);
            p.is_valid().then_some(p)
        });
        match parsed {
            Some(p) => out.push(frame.to_local(p)),
            None => {
                return Err(GridError::BadCentreLine {
                    path: path.to_owned(),
                    line: i + 1,
                    text: line.chars().take(80).collect(),
                });
            }
        }
    }
    if out.is_empty() {
        return Err(GridError::NoPatches);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn extent(w: f64, h: f64) -> RectM {
        RectM::new(PointM::new(0.0, 0.0), PointM::new(w, h))
    }

    #[test]
    fn the_separable_lattice_maximum_equals_the_lists_maximum() {
        let mut strides = Vec::new();
        for (w, h, stride) in [
            (1000.0, 700.0, 36.5),
            (300.0, 150.0, 18.25),
            (73.0, 73.0, 36.5),
        ] {
            let patches = PatchGrid::lattice(extent(w, h), 73.0, stride).unwrap();
            let grid = CellGrid::on_patch_lattice(&patches).unwrap();
            let fast = CellPatchMap::build(&grid, &patches);
            strides.extend(fast.lattice.map(|l| l.per_stride));
            let slow = CellPatchMap {
                lattice: None,
                ..fast.clone()
            };
            let ll: Vec<f32> = (0..patches.len())
                .map(|i| ((i as u32).wrapping_mul(2_654_435_761) % 1000) as f32 / -10.0)
                .collect();
            let (mut a, mut b) = (vec![0.0; grid.len()], vec![0.0; grid.len()]);
            fast.max_to_cells(&ll, &mut a).unwrap();
            slow.max_to_cells(&ll, &mut b).unwrap();
            assert_eq!(a, b, "{w}×{h} stride {stride}");
        }
        // Both the default lattice's pair rule (2 cells per stride) and the general one.
        assert_eq!(strides, [2, 1, 2]);
    }

    #[test]
    fn a_vigor_folder_gives_its_centres_in_file_name_order() {
        let dir = tempfile::tempdir().unwrap();
        for n in [
            "satellite_60.17_24.94.png",
            "satellite_60.16_24.93.png",
            "notes.txt",
        ] {
            std::fs::write(dir.path().join(n), b"").unwrap();
        }
        let frame = LocalFrame::new(LatLon::new(60.16, 24.93));
        let c = read_patch_centres(dir.path(), &frame).unwrap();
        assert_eq!(c.len(), 2);
        assert!(c[0].coords.norm() < 1e-6, "{:?}", c[0]);
        let empty = tempfile::tempdir().unwrap();
        assert!(read_patch_centres(empty.path(), &frame).is_err());
    }

    #[test]
    fn cell_grid_covers_extent() {
        let g = CellGrid::covering(extent(100.0, 41.0), 20.0).unwrap();
        assert_eq!((g.cols, g.rows), (5, 3));
        assert_eq!(g.centre(0, 0), PointM::new(10.0, 10.0));
        assert_eq!(g.cell_of(PointM::new(99.9, 40.5)), Some((2, 4)));
        assert_eq!(g.cell_of(PointM::new(100.1, 1.0)), None);
        assert!(CellGrid::covering(extent(100.0, 41.0), 0.0).is_err());
    }

    #[test]
    fn lattice_has_half_overlap_and_covers_extent() {
        let p = PatchGrid::lattice(extent(1000.0, 500.0), 73.0, 36.5).unwrap();
        let PatchLayout::Lattice { cols, rows, .. } = *p.layout() else {
            panic!("lattice expected")
        };
        assert_eq!(cols, ((1000.0_f64 - 73.0) / 36.5).ceil() as usize + 1);
        assert_eq!(rows, ((500.0_f64 - 73.0) / 36.5).ceil() as usize + 1);
        let last = p.footprint(p.len() - 1);
        assert!(last.max.x >= 1000.0 && last.max.y >= 500.0);
        // An interior point is covered by exactly 4 patches unless it is on a lattice line.
        assert_eq!(p.containing(PointM::new(400.1, 200.3)).len(), 4);
    }

    #[test]
    fn cells_on_the_patch_lattice_are_quarter_patches_exactly_4_by_4_per_patch() {
        let p = PatchGrid::lattice(extent(1000.0, 500.0), 73.0, 36.5).unwrap();
        let g = CellGrid::on_patch_lattice(&p).unwrap();
        assert_eq!(g.cell_size_m, 18.25);
        assert_eq!(g.origin_m, PointM::new(0.0, 0.0));
        let PatchLayout::Lattice { cols, rows, .. } = *p.layout() else {
            panic!("lattice expected")
        };
        assert_eq!((g.cols, g.rows), (2 * (cols - 1) + 4, 2 * (rows - 1) + 4));
        // The grid is exactly the patches' hull.
        let hull = p.footprint(p.len() - 1);
        assert!((g.bounds().max.x - hull.max.x).abs() < 1e-9);
        assert!((g.bounds().max.y - hull.max.y).abs() < 1e-9);
        // Every patch covers exactly 4 × 4 cells: the cells whose centre its footprint holds.
        let cells = CellPatchMap::build(&g, &p);
        let mut per_patch = vec![0usize; p.len()];
        for i in 0..cells.cells() {
            for &q in cells.patches_of(i) {
                per_patch[q as usize] += 1;
            }
        }
        assert!(per_patch.iter().all(|&n| n == 16), "{per_patch:?}");
        // And no cell inside the hull is under no patch.
        assert_eq!(cells.uncovered_cells(), 0);
        // 20 m cells over the extent: not aligned, and cells at the edge under no patch.
        let coarse = CellGrid::covering(extent(1000.0, 500.0), 20.0).unwrap();
        let m = CellPatchMap::build(&coarse, &p);
        let counts: std::collections::BTreeSet<usize> = (0..p.len())
            .map(|q| {
                (0..m.cells())
                    .filter(|&i| m.patches_of(i).contains(&(q as u32)))
                    .count()
            })
            .collect();
        assert!(
            counts.len() > 1,
            "20 m cells cover patches unevenly: {counts:?}"
        );
        // Explicit centres and odd strides have no lattice grid.
        assert!(
            CellGrid::on_patch_lattice(
                &PatchGrid::from_centres(vec![PointM::new(5.0, 5.0)], 73.0).unwrap()
            )
            .is_none()
        );
        assert!(
            CellGrid::on_patch_lattice(
                &PatchGrid::lattice(extent(300.0, 300.0), 73.0, 30.0).unwrap()
            )
            .is_none()
        );
    }

    #[test]
    fn explicit_and_lattice_lookups_agree() {
        let lat = PatchGrid::lattice(extent(600.0, 400.0), 73.0, 36.5).unwrap();
        let exp = PatchGrid::from_centres(lat.centres().to_vec(), 73.0).unwrap();
        for k in 0..500 {
            let q = PointM::new((k * 37 % 600) as f64 + 0.3, (k * 53 % 400) as f64 + 0.7);
            assert_eq!(lat.containing(q), exp.containing(q), "at {q:?}");
        }
    }

    #[test]
    fn cell_patch_map_max_rule_and_uncovered_cells() {
        // Two patches side 40 at x = 20 and x = 100: cells with centres in (0,40) and (80,120).
        let patches = PatchGrid::from_centres(
            vec![PointM::new(20.0, 10.0), PointM::new(100.0, 10.0)],
            40.0,
        )
        .unwrap();
        let grid = CellGrid::new(PointM::new(0.0, 0.0), 20.0, 6, 1);
        let map = CellPatchMap::build(&grid, &patches);
        assert_eq!(map.uncovered_cells(), 2); // centres 50, 70
        let mut cells = vec![0.0f32; 6];
        map.max_to_cells(&[-1.0, -3.0], &mut cells).unwrap();
        assert_eq!(&cells[..2], &[-1.0, -1.0]);
        assert!(cells[2].is_infinite() && cells[3].is_infinite());
        assert_eq!(&cells[4..], &[-3.0, -3.0]);
        assert!(map.max_to_cells(&[-1.0], &mut cells).is_err());
    }

    #[test]
    fn landmarks_belong_to_every_patch_their_geometry_touches() {
        use crate::frame::GeoBox;
        use crate::geometry::Geometry;
        use crate::map::{LandmarkInput, OsmKind, OsmRef};
        use crate::tags::TagBundle;
        let frame = LocalFrame::new(LatLon::new(60.0, 25.0));
        let input = |id: i64, geometry: Geometry, k: &str, v: &str| LandmarkInput {
            osm: OsmRef {
                kind: OsmKind::Way,
                id,
            },
            geometry,
            tags: TagBundle::pruned([(k, v)]),
        };
        let map = LandmarkMap::new(
            frame,
            GeoBox {
                west_deg: 24.99,
                south_deg: 59.99,
                east_deg: 25.01,
                north_deg: 60.01,
            },
            extent(400.0, 100.0),
            "t".into(),
            vec![
                // A street along y = 50 across the whole extent.
                input(
                    1,
                    Geometry::Polyline(vec![PointM::new(0.0, 50.0), PointM::new(400.0, 50.0)]),
                    "highway",
                    "primary",
                ),
                // A kiosk at (10, 10): only in the first column of patches, first row.
                input(2, Geometry::Point(PointM::new(10.0, 10.0)), "shop", "kiosk"),
            ],
        );
        // Side 40 at stride 20: centres x = 20, 40, ..., 380 (19 columns), y = 20, 40, 60, 80.
        let patches = PatchGrid::lattice(map.extent_m(), 40.0, 20.0).unwrap();
        assert_eq!(patches.len(), 19 * 4);
        let m = PatchLandmarks::build(&map, &patches);
        // The street (y = 50) touches the rows centred at y = 40 and 60 (footprints reach 30..70).
        assert_eq!(m.by_landmark.get(0).len(), 19 * 2);
        // The kiosk is in the patch centred at (20, 20) only.
        assert_eq!(m.by_landmark.get(1), &[0]);
        assert_eq!(m.by_patch.get(0), &[1]);
        assert_eq!(m.by_patch.get(19 + 5), &[0]);
    }

    #[test]
    fn patch_centre_files_accept_vigor_names_and_lat_lon_and_name_bad_lines() {
        let frame = LocalFrame::new(LatLon::new(41.88, -87.63));
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("centres.txt");
        std::fs::write(
            &f,
            "# VIGOR Chicago\nsatellite/satellite_41.88_-87.63.png\nlat,lon\n41.8803, -87.6297\n",
        )
        .unwrap();
        let c = read_patch_centres(&f, &frame).unwrap();
        assert_eq!(c.len(), 2);
        assert!(c[0].coords.norm() < 1e-6);
        assert!(
            (c[1].y - 33.4).abs() < 0.5 && (c[1].x - 25.0).abs() < 0.5,
            "{:?}",
            c[1]
        );
        std::fs::write(&f, "41.88,-87.63\nnot a centre\n").unwrap();
        let err = read_patch_centres(&f, &frame).unwrap_err().to_string();
        assert!(err.contains("centres.txt:2"), "{err}");
    }

    #[test]
    fn vigor_names_parse() {
        let p = parse_vigor_satellite_name("x/satellite_41.8812_-87.6231.png").unwrap();
        assert_eq!((p.lat_deg, p.lon_deg), (41.8812, -87.6231));
        assert!(parse_vigor_satellite_name("satellite_41.8.png").is_none());
        assert!(parse_vigor_satellite_name("pano_41.8_-87.6.png").is_none());
    }
}
