//! Opening imagery: the layout of a path (GeoTIFF, a folder of them, XYZ tiles, VIGOR),
//! every raster's header, CRS and bounds.

use super::*;

impl Imagery {
    /// Opens imagery at `path`: a GeoTIFF file, a folder of GeoTIFFs (searched recursively),
    /// an XYZ tile folder or a VIGOR satellite folder (recognised in that order of evidence:
    /// `satellite_*` pictures, numeric zoom folders, `.tif` files). Reads headers only.
    pub fn open(path: &Path, options: &ImageryOptions) -> Result<Imagery, ImageryError> {
        options
            .sample_range
            .validate()
            .map_err(|e| ImageryError::Request(e.to_string()))?;
        let meta = std::fs::metadata(path).map_err(io_err(path))?;
        let mut crss = CrsTable::default();
        let (layout, items) = if meta.is_file() {
            (
                Layout::GeoTiff,
                vec![geotiff_item(path, options, &mut crss)?],
            )
        } else {
            folder_items(path, options, &mut crss)?
        };
        if items.is_empty() {
            return Err(bad(
                path,
                "no imagery found: expected a GeoTIFF file, a folder of .tif files, an XYZ tile folder ({z}/{x}/{y}.png|jpg) or a VIGOR folder (satellite_<lat>_<lon>.png)",
            ));
        }
        let mut rects = Vec::with_capacity(items.len());
        let mut bounds = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for (i, item) in items.iter().enumerate() {
            let b = item_bounds(item, crss.get(item.crs))?;
            bounds = [
                bounds[0].min(b[0]),
                bounds[1].min(b[1]),
                bounds[2].max(b[2]),
                bounds[3].max(b[3]),
            ];
            rects.push(GeomWithData::new(
                Rectangle::from_corners([b[0], b[1]], [b[2], b[3]]),
                i,
            ));
        }
        Ok(Imagery {
            root: path.to_owned(),
            layout,
            crss: crss.0,
            items,
            tree: RTree::bulk_load(rects),
            cache: Mutex::new(Cache::default()),
            options: options.clone(),
            bounds,
        })
    }
}

/// The layout and rasters of the folder `path`: VIGOR pictures, else numeric zoom folders
/// (XYZ tiles), else GeoTIFFs found recursively.
fn folder_items(
    path: &Path,
    options: &ImageryOptions,
    crss: &mut CrsTable,
) -> Result<(Layout, Vec<Item>), ImageryError> {
    let entries = sorted_entries(path)?;
    let vigor: Vec<&PathBuf> = entries
        .iter()
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .and_then(loci_core::grid::parse_vigor_satellite_name)
                .is_some()
                && readable_file(p)
        })
        .collect();
    let zooms: Vec<(u32, &PathBuf)> = entries
        .iter()
        .filter(|p| entry_kind(p) == EntryKind::Dir)
        .filter_map(|p| numeric_name(p).filter(|z| *z <= 30).map(|z| (z, p)))
        .collect();
    if !vigor.is_empty() {
        Ok((Layout::Vigor, vigor_items(path, &vigor, crss)?))
    } else if !zooms.is_empty() {
        let zoom = match options.zoom {
            Some(z) => u32::from(z),
            None => zooms.iter().map(|(z, _)| *z).max().unwrap_or(0),
        };
        let dir = zooms
            .iter()
            .find(|(z, _)| *z == zoom)
            .map(|(_, d)| (*d).clone())
            .ok_or_else(|| {
                bad(
                    path,
                    format!(
                        "no zoom level {zoom} in this tile folder (present: {})",
                        zooms
                            .iter()
                            .map(|(z, _)| z.to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                )
            })?;
        let items = xyz_items(path, &dir, zoom, crss)?;
        Ok((Layout::Xyz { zoom: zoom as u8 }, items))
    } else {
        let mut tiffs = Vec::new();
        walk_tiffs(path, &mut tiffs, 0)?;
        let items = tiffs
            .iter()
            .map(|t| geotiff_item(t, options, crss))
            .collect::<Result<Vec<_>, _>>()?;
        Ok((Layout::GeoTiff, items))
    }
}

/// VIGOR satellite pictures: zoom-20 Web Mercator squares centred on the position their name
/// gives.
fn vigor_items(
    root: &Path,
    pictures: &[&PathBuf],
    crss: &mut CrsTable,
) -> Result<Vec<Item>, ImageryError> {
    let merc = crss.index(3857, root)?;
    let res_m = 2.0 * MERCATOR_HALF_M / (256.0 * f64::from(1u32 << VIGOR_ZOOM));
    let mut items = Vec::with_capacity(pictures.len());
    for p in pictures {
        let centre = p
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(loci_core::grid::parse_vigor_satellite_name)
            .ok_or_else(|| bad(p, "not a VIGOR satellite name"))?;
        let (w, h) = image::image_dimensions(p)
            .map_err(|e| bad(p, format!("not a readable picture: {e}")))?;
        check_picture_side(p, w, h)?;
        let (cx, cy) = crss
            .get(merc)
            .from_wgs84(centre)
            .map_err(|e| bad(p, e.to_string()))?;
        let model_from_pixel = Affine {
            x0: cx - f64::from(w) / 2.0 * res_m,
            xu: res_m,
            xv: 0.0,
            y0: cy + f64::from(h) / 2.0 * res_m,
            yu: 0.0,
            yv: -res_m,
        };
        items.push(picture_item(p, merc, model_from_pixel, w, h, centre)?);
    }
    Ok(items)
}

/// The tiles `{x}/{y}.png|jpg` of zoom folder `dir` (every tile the size of the first).
fn xyz_items(
    root: &Path,
    dir: &Path,
    zoom: u32,
    crss: &mut CrsTable,
) -> Result<Vec<Item>, ImageryError> {
    let merc = crss.index(3857, root)?;
    let n = f64::from(1u32 << zoom);
    let tile_m = 2.0 * MERCATOR_HALF_M / n;
    let mut size: Option<(u32, u32)> = None;
    let mut items = Vec::new();
    for xdir in sorted_entries(dir)?
        .into_iter()
        .filter(|p| entry_kind(p) == EntryKind::Dir)
    {
        let Some(x) = numeric_name(&xdir) else {
            continue;
        };
        for tile in sorted_entries(&xdir)? {
            if !has_ext(&tile, &["png", "jpg", "jpeg"]) || !readable_file(&tile) {
                continue;
            }
            let Some(y) = numeric_name(&tile) else {
                continue;
            };
            if f64::from(x) >= n || f64::from(y) >= n {
                return Err(bad(
                    &tile,
                    format!("tile {zoom}/{x}/{y} does not exist at zoom {zoom}"),
                ));
            }
            let (w, h) = match size {
                Some(s) => s,
                None => {
                    let s = image::image_dimensions(&tile)
                        .map_err(|e| bad(&tile, format!("not a readable picture: {e}")))?;
                    check_picture_side(&tile, s.0, s.1)?;
                    size = Some(s);
                    s
                }
            };
            let model_from_pixel = Affine {
                x0: -MERCATOR_HALF_M + f64::from(x) * tile_m,
                xu: tile_m / f64::from(w),
                xv: 0.0,
                y0: MERCATOR_HALF_M - f64::from(y) * tile_m,
                yu: 0.0,
                yv: -tile_m / f64::from(h),
            };
            let (cx, cy) = model_from_pixel.apply(f64::from(w) / 2.0, f64::from(h) / 2.0);
            let centre = crss
                .get(merc)
                .to_wgs84(cx, cy)
                .map_err(|e| bad(&tile, e.to_string()))?;
            items.push(picture_item(&tile, merc, model_from_pixel, w, h, centre)?);
        }
    }
    Ok(items)
}

fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>, ImageryError> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(io_err(dir))? {
        out.push(e.map_err(io_err(dir))?.path());
    }
    out.sort();
    Ok(out)
}

/// What a folder entry is to the mosaic walk: regular files (or links to one) are read;
/// folders are walked unless reached through a link (a link cycle would never end); anything
/// else — FIFOs, sockets, devices, dangling links — is skipped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum EntryKind {
    File,
    Dir,
    Skip(&'static str),
}

fn entry_kind(p: &Path) -> EntryKind {
    let Ok(lm) = std::fs::symlink_metadata(p) else {
        return EntryKind::Skip("cannot be read");
    };
    let t = lm.file_type();
    if t.is_dir() {
        return EntryKind::Dir;
    }
    if t.is_file() {
        return EntryKind::File;
    }
    if t.is_symlink() {
        return match std::fs::metadata(p) {
            Ok(m) if m.is_file() => EntryKind::File,
            Ok(m) if m.is_dir() => EntryKind::Skip("a link to a folder (links are not followed)"),
            Ok(_) => EntryKind::Skip("a link to something that is not a regular file"),
            Err(_) => EntryKind::Skip("a dangling link"),
        };
    }
    EntryKind::Skip("not a regular file (a FIFO, socket or device)")
}

/// Whether `p` is a regular file (or a link to one); anything else is skipped with a warning.
fn readable_file(p: &Path) -> bool {
    match entry_kind(p) {
        EntryKind::File => true,
        EntryKind::Dir => false,
        EntryKind::Skip(why) => {
            eprintln!("warning: imagery: skipped {}: {why}", p.display());
            false
        }
    }
}

/// Every GeoTIFF under `dir` (at most 8 folders deep), each file once (a link to a file
/// already found is not counted again), without following folder links.
fn walk_tiffs(dir: &Path, out: &mut Vec<PathBuf>, depth: usize) -> Result<(), ImageryError> {
    let mut seen = std::collections::HashSet::new();
    walk_tiffs_into(dir, out, depth, &mut seen)
}

fn walk_tiffs_into(
    dir: &Path,
    out: &mut Vec<PathBuf>,
    depth: usize,
    seen: &mut std::collections::HashSet<PathBuf>,
) -> Result<(), ImageryError> {
    for p in sorted_entries(dir)? {
        match entry_kind(&p) {
            EntryKind::Dir if depth < 8 => walk_tiffs_into(&p, out, depth + 1, seen)?,
            EntryKind::Dir => {}
            EntryKind::File if has_ext(&p, &["tif", "tiff"]) => {
                let key = p.canonicalize().unwrap_or_else(|_| p.clone());
                if seen.insert(key) {
                    out.push(p);
                }
            }
            EntryKind::File => {}
            EntryKind::Skip(why) => {
                eprintln!("warning: imagery: skipped {}: {why}", p.display());
            }
        }
    }
    Ok(())
}

fn numeric_name(p: &Path) -> Option<u32> {
    p.file_stem()?.to_str()?.parse().ok()
}

fn check_picture_side(p: &Path, w: u32, h: u32) -> Result<(), ImageryError> {
    if w == 0 || h == 0 || w > MAX_PICTURE_SIDE_PX || h > MAX_PICTURE_SIDE_PX {
        return Err(bad(
            p,
            format!("{w}×{h} px is not a tile size (1..={MAX_PICTURE_SIDE_PX} px a side)"),
        ));
    }
    Ok(())
}

fn picture_item(
    p: &Path,
    crs: usize,
    model_from_pixel: Affine,
    w: u32,
    h: u32,
    centre: LatLon,
) -> Result<Item, ImageryError> {
    Ok(Item {
        path: p.to_owned(),
        decode: Decode::Picture,
        crs,
        pixel_from_model: model_from_pixel
            .inverse()
            .ok_or_else(|| bad(p, "degenerate georeferencing"))?,
        width: w as usize,
        height: h as usize,
        centre,
    })
}

/// The distinct CRSs of a source's rasters, each built once.
#[derive(Default)]
struct CrsTable(Vec<Crs>);

impl CrsTable {
    /// The index of EPSG `code`, built on first use; an unknown code names `file`.
    fn index(&mut self, code: u16, file: &Path) -> Result<usize, ImageryError> {
        if let Some(i) = self.0.iter().position(|c| c.code() == code) {
            return Ok(i);
        }
        let c = Crs::epsg(code).map_err(|e| ImageryError::UnknownCrs {
            path: file.to_owned(),
            message: e.to_string(),
        })?;
        self.0.push(c);
        Ok(self.0.len() - 1)
    }

    /// CRS `i` (an index [`CrsTable::index`] returned).
    fn get(&self, i: usize) -> &Crs {
        &self.0[i]
    }
}

fn geotiff_item(
    path: &Path,
    options: &ImageryOptions,
    crss: &mut CrsTable,
) -> Result<Item, ImageryError> {
    if !has_ext(path, &["tif", "tiff"]) {
        return Err(bad(
            path,
            "not a GeoTIFF (.tif/.tiff); pass a GeoTIFF, or a folder of GeoTIFFs, XYZ tiles or VIGOR patches",
        ));
    }
    let header = geotiff::read_header(path)?;
    let code = match (options.crs, header.epsg) {
        (Some(c), _) | (None, Some(c)) => c,
        (None, None) => {
            return Err(ImageryError::UnknownCrs {
                path: path.to_owned(),
                message: header.epsg_missing.unwrap_or_else(|| "no EPSG code".into()),
            });
        }
    };
    let crs = crss.index(code, path)?;
    let pixel_from_model = header
        .model_from_pixel
        .inverse()
        .ok_or_else(|| bad(path, "degenerate georeferencing"))?;
    let (cx, cy) = header
        .model_from_pixel
        .apply(header.width as f64 / 2.0, header.height as f64 / 2.0);
    let centre = crss
        .get(crs)
        .to_wgs84(cx, cy)
        .map_err(|e| bad(path, e.to_string()))?;
    Ok(Item {
        path: path.to_owned(),
        decode: Decode::GeoTiff,
        crs,
        pixel_from_model,
        width: header.width,
        height: header.height,
        centre,
    })
}

/// The item's geographic bounds `[lon_min, lat_min, lon_max, lat_max]`, from its border
/// sampled every eighth of a side (plus a small margin for the curvature between samples).
fn item_bounds(item: &Item, crs: &Crs) -> Result<[f64; 4], ImageryError> {
    let model_from_pixel = item
        .pixel_from_model
        .inverse()
        .ok_or_else(|| bad(&item.path, "degenerate georeferencing"))?;
    let (w, h) = (item.width as f64, item.height as f64);
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for k in 0..=8 {
        let t = f64::from(k) / 8.0;
        for (u, v) in [(t * w, 0.0), (t * w, h), (0.0, t * h), (w, t * h)] {
            let (x, y) = model_from_pixel.apply(u, v);
            let g = crs
                .to_wgs84(x, y)
                .map_err(|m| bad(&item.path, format!("lies outside its CRS's domain: {m}")))?;
            b = [
                b[0].min(g.lon_deg),
                b[1].min(g.lat_deg),
                b[2].max(g.lon_deg),
                b[3].max(g.lat_deg),
            ];
        }
    }
    let mx = (b[2] - b[0]) * 0.01;
    let my = (b[3] - b[1]) * 0.01;
    Ok([b[0] - mx, b[1] - my, b[2] + mx, b[3] + my])
}
