use super::*;

fn pan1() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/imagery/pan1.tif")
}

#[test]
fn affine_inverse_round_trips() {
    let a = Affine {
        x0: 593270.29,
        xu: 0.5,
        xv: 0.01,
        y0: 5747657.42,
        yu: -0.02,
        yv: -0.5,
    };
    let inv = a.inverse().unwrap();
    let (x, y) = a.apply(123.4, 567.8);
    let (u, v) = inv.apply(x, y);
    assert!((u - 123.4).abs() < 1e-6 && (v - 567.8).abs() < 1e-6);
    assert!(Affine { xu: 0.0, ..a }.inverse().is_some());
    assert!(
        Affine {
            xu: 0.0,
            xv: 0.0,
            ..a
        }
        .inverse()
        .is_none()
    );
}

#[test]
fn reads_the_rotterdam_geotiff_header() {
    let h = read_header(&pan1()).unwrap();
    assert_eq!((h.width, h.height), (600, 600));
    assert_eq!(h.epsg, Some(32631));
    let (x, y) = h.model_from_pixel.apply(0.0, 0.0);
    assert!(
        (x - 593270.2919).abs() < 1e-3 && (y - 5747657.4159).abs() < 1e-3,
        "{x} {y}"
    );
    assert!((h.model_from_pixel.xu - 0.5).abs() < 1e-4);
}

#[test]
fn node_interpolation_matches_the_exact_mapping_to_a_thousandth_of_a_pixel() {
    let img = Imagery::open(&pan1(), &ImageryOptions::default()).unwrap();
    let centre = img.items[0].centre;
    let frame = LocalFrame::new(LatLon::new(centre.lat_deg + 0.01, centre.lon_deg - 0.02));
    let c = frame.to_local(centre);
    let (side, px) = (73.0, 224usize);
    let nodes = node_positions(px);
    let pixel_m = side / px as f64;
    let local = |a: f64, b: f64| {
        PointM::new(
            c.x - side / 2.0 + (b + 0.5) * pixel_m,
            c.y + side / 2.0 - (a + 0.5) * pixel_m,
        )
    };
    let mut uv = Vec::new();
    for &a in &nodes {
        for &b in &nodes {
            uv.push(
                img.exact_pixel_of(0, frame.to_geo(local(a as f64, b as f64)))
                    .unwrap(),
            );
        }
    }
    let mut worst: f64 = 0.0;
    for a in (0..px).step_by(7) {
        for b in (0..px).step_by(5) {
            let (ka, ta) = segment(&nodes, a);
            let (kb, tb) = segment(&nodes, b);
            let (u, v) = interpolate(&uv, nodes.len(), ka, ta, kb, tb);
            let (eu, ev) = img
                .exact_pixel_of(0, frame.to_geo(local(a as f64, b as f64)))
                .unwrap();
            worst = worst.max((u - eu).abs()).max((v - ev).abs());
        }
    }
    assert!(worst < 1e-3, "worst interpolation error {worst} px");
}

#[test]
fn a_crop_inside_is_covered_and_one_astride_the_edge_is_partly_black() {
    let img = Imagery::open(&pan1(), &ImageryOptions::default()).unwrap();
    let centre = img.items[0].centre;
    let frame = LocalFrame::new(centre);
    let crop = img.crop(&frame, PointM::new(0.0, 0.0), 100.0, 64).unwrap();
    assert_eq!(crop.covered_px, 64 * 64);
    assert!(crop.rgb.iter().any(|&v| v > 0));
    // Gray replicated to RGB.
    assert!(
        crop.rgb
            .chunks_exact(3)
            .all(|p| p[0] == p[1] && p[1] == p[2])
    );
    // 150 m east: the image is 300 m wide, so the east half of the crop is outside.
    let crop = img
        .crop(&frame, PointM::new(150.0, 0.0), 100.0, 64)
        .unwrap();
    let f = crop.coverage();
    assert!((f - 0.5).abs() < 0.05, "coverage {f}");
    let east_black = (0..64).all(|r| crop.rgb[3 * (r * 64 + 63)] == 0);
    assert!(east_black);
    assert!(!img.contains(frame.to_geo(PointM::new(400.0, 0.0))));
    assert!(img.contains(centre));
    assert!((img.coverage(&frame, PointM::new(150.0, 0.0), 100.0, 10) - 0.5).abs() < 0.11);
}

#[test]
fn bad_requests_and_inputs_are_named() {
    let img = Imagery::open(&pan1(), &ImageryOptions::default()).unwrap();
    let frame = LocalFrame::new(img.items[0].centre);
    assert!(img.crop(&frame, PointM::new(0.0, 0.0), 0.0, 64).is_err());
    assert!(img.crop(&frame, PointM::new(0.0, 0.0), 10.0, 0).is_err());
    assert!(
        img.crop(&frame, PointM::new(0.0, 0.0), f64::NAN, 8)
            .is_err()
    );
    let dir = tempfile::tempdir().unwrap();
    let e = Imagery::open(dir.path(), &ImageryOptions::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no imagery found"), "{e}");
    let fake = dir.path().join("x.tif");
    std::fs::write(&fake, b"not a tiff").unwrap();
    let e = Imagery::open(&fake, &ImageryOptions::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("x.tif") && e.contains("TIFF"), "{e}");
    // A plain TIFF without georeferencing.
    let plain = dir.path().join("plain.tif");
    {
        let f = std::fs::File::create(&plain).unwrap();
        let mut enc = tiff::encoder::TiffEncoder::new(f).unwrap();
        enc.write_image::<tiff::encoder::colortype::RGB8>(4, 4, &[0u8; 48])
            .unwrap();
    }
    let e = Imagery::open(&plain, &ImageryOptions::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("plain.tif") && e.contains("georeferencing"),
        "{e}"
    );
}

/// Writes an XYZ tile folder at zoom `z` covering the tiles around `p`, each tile filled with
/// a colour that encodes its (x, y), and checks that crops read the right tile.
#[test]
fn xyz_tiles_are_read_in_web_mercator_with_rows_from_the_north() {
    let dir = tempfile::tempdir().unwrap();
    let z = 17u32;
    let p = LatLon::new(51.92, 4.48);
    let n = f64::from(1u32 << z);
    let xt = ((p.lon_deg + 180.0) / 360.0 * n).floor() as u32;
    let lat = p.lat_deg.to_radians();
    let yt = ((1.0 - (lat.tan() + 1.0 / lat.cos()).ln() / std::f64::consts::PI) / 2.0 * n).floor()
        as u32;
    for dx in 0..2u32 {
        for dy in 0..2u32 {
            let (x, y) = (xt + dx, yt + dy);
            let d = dir.path().join(format!("{z}/{x}"));
            std::fs::create_dir_all(&d).unwrap();
            let img = image::RgbImage::from_pixel(
                256,
                256,
                image::Rgb([(10 + 100 * dx) as u8, (10 + 100 * dy) as u8, 7]),
            );
            img.save(d.join(format!("{y}.png"))).unwrap();
        }
    }
    let img = Imagery::open(dir.path(), &ImageryOptions::default()).unwrap();
    assert_eq!(img.layout(), Layout::Xyz { zoom: 17 });
    assert_eq!(img.rasters(), 4);
    let frame = LocalFrame::new(p);
    let crop = img.crop(&frame, PointM::new(0.0, 0.0), 2.0, 4).unwrap();
    assert_eq!(crop.covered_px, 16);
    // p lies in tile (xt, yt): colour (10, 10).
    assert_eq!(&crop.rgb[0..3], &[10, 10, 7]);
    // A point one tile (≈ 190 m at zoom 17) south-east lies in (xt+1, yt+1).
    let tile_m = 2.0 * MERCATOR_HALF_M / n * p.lat_deg.to_radians().cos();
    let (x0, y0) = (
        ((f64::from(xt) + 1.5) / n * 360.0) - 180.0,
        (std::f64::consts::PI * (1.0 - 2.0 * (f64::from(yt) + 1.5) / n))
            .sinh()
            .atan()
            .to_degrees(),
    );
    let q = frame.to_local(LatLon::new(y0, x0));
    assert!(q.x > 0.0 && q.y < 0.0 && q.x < 2.0 * tile_m);
    let crop = img.crop(&frame, q, 2.0, 2).unwrap();
    assert_eq!(&crop.rgb[0..3], &[110, 110, 7]);
}

#[test]
fn vigor_folders_define_centres_and_cover_about_73_m_at_chicago() {
    let dir = tempfile::tempdir().unwrap();
    let centre = LatLon::new(41.88, -87.63);
    image::RgbImage::from_pixel(640, 640, image::Rgb([50, 60, 70]))
        .save(dir.path().join(format!(
            "satellite_{}_{}.png",
            centre.lat_deg, centre.lon_deg
        )))
        .unwrap();
    let img = Imagery::open(dir.path(), &ImageryOptions::default()).unwrap();
    assert_eq!(img.layout(), Layout::Vigor);
    assert_eq!(img.vigor_centres().unwrap(), vec![centre]);
    let frame = LocalFrame::new(centre);
    // 640 px × 0.149 m × cos(41.88°) ≈ 71 m across.
    assert_eq!(
        img.crop(&frame, PointM::new(0.0, 0.0), 70.0, 32)
            .unwrap()
            .covered_px,
        32 * 32
    );
    let c = img.crop(&frame, PointM::new(0.0, 0.0), 74.0, 74).unwrap();
    assert!(
        c.covered_px < 74 * 74 && c.covered_px > 70 * 70,
        "{}",
        c.covered_px
    );
}

/// Writes a 64 × 64 px GeoTIFF at 1 m in EPSG:27700 (British National Grid) with the
/// GeoKeys `GTModelType = 1`, `GTRasterType = 1`, `ProjectedCSType = 27700` and, when given,
/// `GeogTOWGS84GeoKey` (its seven doubles in GeoDoubleParams).
fn british_tiff(path: &std::path::Path, towgs84: Option<[f64; 7]>) {
    british_tiff_scaled(path, towgs84, [1.0, 1.0]);
}

/// [`british_tiff`] with the pixel scale `scale` (x, y) in ModelPixelScale.
fn british_tiff_scaled(path: &std::path::Path, towgs84: Option<[f64; 7]>, scale: [f64; 2]) {
    use tiff::tags::Tag;
    let (w, h) = (64u32, 64u32);
    let pixels: Vec<u8> = (0..w * h * 3).map(|i| (i * 37 % 251) as u8).collect();
    let mut keys: Vec<u16> = vec![1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, 27700];
    if towgs84.is_some() {
        keys[3] = 4;
        // GeogTOWGS84GeoKey (2062) sorts before ProjectedCSTypeGeoKey (3072).
        keys.splice(12..12, [2062, 34736, 7, 0]);
    }
    let f = std::fs::File::create(path).unwrap();
    let mut enc = tiff::encoder::TiffEncoder::new(f).unwrap();
    let mut img = enc
        .new_image::<tiff::encoder::colortype::RGB8>(w, h)
        .unwrap();
    let e = img.encoder();
    e.write_tag(Tag::Unknown(33550), &[scale[0], scale[1], 0.0][..])
        .unwrap();
    e.write_tag(
        Tag::Unknown(33922),
        &[0.0f64, 0.0, 0.0, 530_000.0, 180_064.0, 0.0][..],
    )
    .unwrap();
    e.write_tag(Tag::Unknown(34735), &keys[..]).unwrap();
    if let Some(t) = towgs84 {
        e.write_tag(Tag::Unknown(34736), &t[..]).unwrap();
    }
    img.write_data(&pixels).unwrap();
}

/// A GeoTIFF whose GeoKeys name an EPSG code is read as that code, with the code's own datum
/// shift, whatever `GeogTOWGS84GeoKey` beside it says — as GDAL reads it (rasterio 1.4.4 /
/// GDAL 3.10.3 give such a file the CRS EPSG:27700, no TOWGS84). So a file with the key and
/// one without crop to the same pixels.
#[test]
fn an_epsg_code_wins_over_a_towgs84_key_beside_it() {
    let dir = tempfile::tempdir().unwrap();
    let (plain, keyed) = (dir.path().join("plain.tif"), dir.path().join("keyed.tif"));
    british_tiff(&plain, None);
    british_tiff(
        &keyed,
        Some([546.448, -125.157, 542.06, 0.0, 0.0, 0.0, 0.0]),
    );
    let (a, b) = (
        Imagery::open(&plain, &ImageryOptions::default()).unwrap(),
        Imagery::open(&keyed, &ImageryOptions::default()).unwrap(),
    );
    assert_eq!(a.crss[a.items[0].crs].code(), 27700);
    assert_eq!(b.crss[b.items[0].crs].code(), 27700);
    let centre = a.items[0].centre;
    let frame = LocalFrame::new(centre);
    let (ca, cb) = (
        a.crop(&frame, PointM::new(0.0, 0.0), 40.0, 40).unwrap(),
        b.crop(&frame, PointM::new(0.0, 0.0), 40.0, 40).unwrap(),
    );
    assert!(ca.covered_px == 40 * 40 && ca.rgb == cb.rgb);
}

/// Issue 28 item 10: a mosaic folder is walked without following folder links, reads only
/// regular files (or links to one) and counts each raster once: beside one GeoTIFF, ten
/// links to the folder itself, a link to the GeoTIFF, a FIFO and a dangling link, all named
/// `.tif`, give one raster, at once.
#[test]
fn a_mosaic_ignores_link_cycles_fifos_and_dangling_links() {
    let dir = tempfile::tempdir().unwrap();
    british_tiff(&dir.path().join("a.tif"), None);
    for i in 0..10 {
        std::os::unix::fs::symlink(dir.path(), dir.path().join(format!("self{i}"))).unwrap();
    }
    std::os::unix::fs::symlink(dir.path().join("a.tif"), dir.path().join("b.tif")).unwrap();
    std::os::unix::fs::symlink(dir.path().join("missing.tif"), dir.path().join("d.tif")).unwrap();
    let fifo = dir.path().join("c.tif");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    let img = Imagery::open(dir.path(), &ImageryOptions::default()).unwrap();
    assert_eq!(img.rasters(), 1);
}

/// Issue 28 item 14: a NaN or infinite pixel scale is named as such, a zero one as zero, with
/// the file — not as "degenerate".
#[test]
fn a_non_finite_or_zero_pixel_scale_is_named() {
    let dir = tempfile::tempdir().unwrap();
    for (scale, want) in [
        ([f64::NAN, 1.0], "ModelPixelScale value 1 of 3 is NaN"),
        ([1.0, f64::INFINITY], "ModelPixelScale value 2 of 3 is inf"),
        ([0.0, 1.0], "ModelPixelScale is 0 × 1: a pixel size of zero"),
    ] {
        let f = dir.path().join("bad.tif");
        british_tiff_scaled(&f, None, scale);
        let e = Imagery::open(&f, &ImageryOptions::default())
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains(want) && e.contains("bad.tif"), "{e}");
    }
}
