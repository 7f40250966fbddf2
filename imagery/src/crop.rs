//! Rendering a north-up crop: exact projection at a lattice of nodes, bilinear in between,
//! rasters decoded on demand and cached.

use super::*;

impl Imagery {
    /// Renders the north-up square of side `side_m` metres centred at `centre_m` in `frame`,
    /// axis-aligned in that frame, `px × px` pixels (see the crate docs for how).
    pub fn crop(
        &self,
        frame: &LocalFrame,
        centre_m: PointM,
        side_m: f64,
        px: usize,
    ) -> Result<Crop, ImageryError> {
        if !(1..=MAX_CROP_PX).contains(&px) {
            return Err(ImageryError::Request(format!(
                "crop size {px} px is outside 1..={MAX_CROP_PX}"
            )));
        }
        if !(side_m.is_finite() && side_m > 0.0 && side_m <= MAX_CROP_SIDE_M) {
            return Err(ImageryError::Request(format!(
                "crop side {side_m} m is outside (0, {MAX_CROP_SIDE_M}]"
            )));
        }
        let pixel_m = side_m / px as f64;
        let local = |a: f64, b: f64| {
            PointM::new(
                centre_m.x - side_m / 2.0 + (b + 0.5) * pixel_m,
                centre_m.y + side_m / 2.0 - (a + 0.5) * pixel_m,
            )
        };
        // Candidate rasters: those whose bounds meet the crop's, nearest centre first.
        let corners: Vec<LatLon> = [
            (-0.5, -0.5),
            (-0.5, px as f64 - 0.5),
            (px as f64 - 0.5, -0.5),
            (px as f64 - 0.5, px as f64 - 0.5),
        ]
        .iter()
        .map(|&(a, b)| frame.to_geo(local(a, b)))
        .collect();
        let candidates = self.candidates(&corners, frame.to_geo(centre_m));

        let nodes = node_positions(px);
        let mut filled = vec![false; px * px];
        let mut acc = vec![0.0f32; 3 * px * px];
        let mut covered = 0usize;
        let mut node_uv = vec![(f64::NAN, f64::NAN); nodes.len() * nodes.len()];
        for i in candidates {
            if covered == px * px {
                break;
            }
            let item = &self.items[i];
            if !self.project_nodes(i, frame, &nodes, &local, &mut node_uv) {
                continue;
            }
            let raster = self.raster(i)?;
            if raster.width() != item.width || raster.height() != item.height {
                return Err(bad(
                    &item.path,
                    format!(
                        "is {}×{} px, but the layout says {}×{} (tiles of one zoom level must share a size)",
                        raster.width(),
                        raster.height(),
                        item.width,
                        item.height
                    ),
                ));
            }
            for a in 0..px {
                let (ka, ta) = segment(&nodes, a);
                for b in 0..px {
                    let idx = a * px + b;
                    if filled[idx] {
                        continue;
                    }
                    let (kb, tb) = segment(&nodes, b);
                    let (u, v) = interpolate(&node_uv, nodes.len(), ka, ta, kb, tb);
                    if let Some(rgb) = raster.sample(u, v) {
                        acc[3 * idx..3 * idx + 3].copy_from_slice(&rgb);
                        filled[idx] = true;
                        covered += 1;
                    }
                }
            }
        }
        let rgb = acc
            .iter()
            .map(|v| v.round().clamp(0.0, 255.0) as u8)
            .collect();
        Ok(Crop {
            px,
            rgb,
            covered_px: covered,
        })
    }

    /// The rasters whose bounds meet the box of `corners` (WGS84), nearest `centre` first.
    fn candidates(&self, corners: &[LatLon], centre: LatLon) -> Vec<usize> {
        let fold = |f: fn(&LatLon) -> f64, start: f64, pick: fn(f64, f64) -> f64| {
            corners.iter().map(f).fold(start, pick)
        };
        let lo = [
            fold(|c| c.lon_deg, f64::INFINITY, f64::min),
            fold(|c| c.lat_deg, f64::INFINITY, f64::min),
        ];
        let hi = [
            fold(|c| c.lon_deg, f64::NEG_INFINITY, f64::max),
            fold(|c| c.lat_deg, f64::NEG_INFINITY, f64::max),
        ];
        let coslat = centre.lat_deg.to_radians().cos();
        let mut candidates: Vec<(f64, usize)> = self
            .tree
            .locate_in_envelope_intersecting(&AABB::from_corners(lo, hi))
            .map(|r| {
                let c = self.items[r.data].centre;
                let d = ((c.lon_deg - centre.lon_deg) * coslat).powi(2)
                    + (c.lat_deg - centre.lat_deg).powi(2);
                (d, r.data)
            })
            .collect();
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        candidates.into_iter().map(|(_, i)| i).collect()
    }

    /// Projects the crop's lattice `nodes` (rows × columns, crop pixels; `local` maps one to
    /// the frame) into raster `i`'s pixels, into `node_uv`; false when the lattice misses the
    /// raster by more than one node step.
    fn project_nodes(
        &self,
        i: usize,
        frame: &LocalFrame,
        nodes: &[usize],
        local: &dyn Fn(f64, f64) -> PointM,
        node_uv: &mut [(f64, f64)],
    ) -> bool {
        let item = &self.items[i];
        let crs = &self.crss[item.crs];
        for (na, &a) in nodes.iter().enumerate() {
            for (nb, &b) in nodes.iter().enumerate() {
                let g = frame.to_geo(local(a as f64, b as f64));
                node_uv[na * nodes.len() + nb] = match crs.from_wgs84(g) {
                    Ok((x, y)) => item.pixel_from_model.apply(x, y),
                    Err(_) => (f64::NAN, f64::NAN),
                };
            }
        }
        let (umin, umax, vmin, vmax) = node_uv.iter().fold(
            (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ),
            |(a, b, c, d), &(u, v)| (a.min(u), b.max(u), c.min(v), d.max(v)),
        );
        let margin = NODE_STEP_PX as f64;
        !(umax < -margin
            || vmax < -margin
            || umin > item.width as f64 + margin
            || vmin > item.height as f64 + margin)
    }

    /// The decoded raster `i`, from the cache or decoded now.
    fn raster(&self, i: usize) -> Result<Arc<Rgb8>, ImageryError> {
        {
            let mut cache = self
                .cache
                .lock()
                .map_err(|_| ImageryError::Request("imagery cache poisoned".into()))?;
            cache.tick += 1;
            let tick = cache.tick;
            if let Some(e) = cache.entries.get_mut(&i) {
                e.1 = tick;
                return Ok(e.0.clone());
            }
        }
        let item = &self.items[i];
        let max_bytes = self.options.max_raster_mb.saturating_mul(1 << 20);
        let raster = Arc::new(match item.decode {
            Decode::GeoTiff => geotiff::decode(&item.path, &self.options.sample_range, max_bytes)?,
            Decode::Picture => decode_picture(&item.path, max_bytes)?,
        });
        let mut cache = self
            .cache
            .lock()
            .map_err(|_| ImageryError::Request("imagery cache poisoned".into()))?;
        let budget = self.options.cache_mb.saturating_mul(1 << 20);
        cache.tick += 1;
        let tick = cache.tick;
        if cache.entries.insert(i, (raster.clone(), tick)).is_none() {
            cache.bytes += raster.bytes();
        }
        while cache.bytes > budget && cache.entries.len() > 1 {
            let Some(oldest) = cache
                .entries
                .iter()
                .filter(|(k, _)| **k != i)
                .min_by_key(|(_, (_, t))| *t)
                .map(|(k, _)| *k)
            else {
                break;
            };
            if let Some((r, _)) = cache.entries.remove(&oldest) {
                cache.bytes -= r.bytes();
            }
        }
        Ok(raster)
    }
}

fn decode_picture(path: &Path, max_bytes: usize) -> Result<Rgb8, ImageryError> {
    let mut reader = image::ImageReader::open(path)
        .map_err(io_err(path))?
        .with_guessed_format()
        .map_err(io_err(path))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_PICTURE_SIDE_PX);
    limits.max_image_height = Some(MAX_PICTURE_SIDE_PX);
    limits.max_alloc = Some(max_bytes as u64);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| bad(path, format!("cannot decode: {e}")))?
        .to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    Rgb8::new(w, h, img.into_raw()).ok_or_else(|| bad(path, "empty picture"))
}

/// Output-pixel positions of the exactly projected nodes: every [`NODE_STEP_PX`] and the last.
pub(crate) fn node_positions(px: usize) -> Vec<usize> {
    let mut nodes: Vec<usize> = (0..px).step_by(NODE_STEP_PX).collect();
    if nodes.last() != Some(&(px - 1)) {
        nodes.push(px - 1);
    }
    nodes
}

/// The node segment containing output pixel `j` and the position within it.
pub(crate) fn segment(nodes: &[usize], j: usize) -> (usize, f64) {
    if nodes.len() == 1 {
        return (0, 0.0);
    }
    let k = (j / NODE_STEP_PX).min(nodes.len() - 2);
    let (a, b) = (nodes[k], nodes[k + 1]);
    (k, (j - a) as f64 / (b - a) as f64)
}

pub(crate) fn interpolate(
    uv: &[(f64, f64)],
    n: usize,
    ka: usize,
    ta: f64,
    kb: usize,
    tb: f64,
) -> (f64, f64) {
    if n == 1 {
        return uv[0];
    }
    let at = |a: usize, b: usize| uv[a * n + b];
    let (p00, p01, p10, p11) = (
        at(ka, kb),
        at(ka, kb + 1),
        at(ka + 1, kb),
        at(ka + 1, kb + 1),
    );
    let lerp = |x: f64, y: f64, t: f64| x + (y - x) * t;
    let u = lerp(lerp(p00.0, p01.0, tb), lerp(p10.0, p11.0, tb), ta);
    let v = lerp(lerp(p00.1, p01.1, tb), lerp(p10.1, p11.1, tb), ta);
    (u, v)
}
