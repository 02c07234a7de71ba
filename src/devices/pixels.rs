//! Camera pixel formats to the RGB frames the detector reads: Mono8 and the
//! four 8-bit Bayer layouts, and the centre crop that turns the search
//! camera's 264×224 region into 224×224.

/// The colour filter of an 8-bit Bayer sensor, named by its top-left 2×2.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bayer {
    Rggb,
    Bggr,
    Grbg,
    Gbrg,
}

/// A sensor's pixel layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelLayout {
    Mono8,
    Bayer8(Bayer),
    Rgb8,
}

impl PixelLayout {
    /// By its GenICam PixelFormat name.
    pub fn from_name(name: &str) -> Option<PixelLayout> {
        Some(match name {
            "Mono8" => PixelLayout::Mono8,
            "BayerRG8" => PixelLayout::Bayer8(Bayer::Rggb),
            "BayerBG8" => PixelLayout::Bayer8(Bayer::Bggr),
            "BayerGR8" => PixelLayout::Bayer8(Bayer::Grbg),
            "BayerGB8" => PixelLayout::Bayer8(Bayer::Gbrg),
            "RGB8" | "RGB8Packed" => PixelLayout::Rgb8,
            _ => return None,
        })
    }

    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelLayout::Rgb8 => 3,
            _ => 1,
        }
    }
}

/// Which colour (0 R, 1 G, 2 B) the filter puts over pixel `(x, y)`.
fn filter_colour(b: Bayer, x: usize, y: usize) -> usize {
    let (odd_x, odd_y) = (x % 2 == 1, y % 2 == 1);
    // The colour at (0,0), (1,0), (0,1), (1,1).
    let quad = match b {
        Bayer::Rggb => [0, 1, 1, 2],
        Bayer::Bggr => [2, 1, 1, 0],
        Bayer::Grbg => [1, 0, 2, 1],
        Bayer::Gbrg => [1, 2, 0, 1],
    };
    quad[odd_x as usize + 2 * odd_y as usize]
}

/// Bilinear demosaicing: each missing colour is the mean of the nearest
/// pixels (in the 3×3 neighbourhood, clamped at the edges) that carry it.
pub fn debayer(raw: &[u8], width: usize, height: usize, b: Bayer) -> Vec<u8> {
    let mut rgb = vec![0u8; width * height * 3];
    for y in 0..height {
        for x in 0..width {
            let mut sum = [0u32; 3];
            let mut n = [0u32; 3];
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                    if xx < 0 || yy < 0 || xx >= width as i64 || yy >= height as i64 {
                        continue;
                    }
                    let (xx, yy) = (xx as usize, yy as usize);
                    let c = filter_colour(b, xx, yy);
                    sum[c] += raw[yy * width + xx] as u32;
                    n[c] += 1;
                }
            }
            let own = filter_colour(b, x, y);
            for c in 0..3 {
                let v = if c == own {
                    raw[y * width + x] as u32
                } else {
                    (sum[c] + n[c] / 2).checked_div(n[c]).unwrap_or(0)
                };
                rgb[(y * width + x) * 3 + c] = v as u8;
            }
        }
    }
    rgb
}

/// Grey to RGB: each value three times.
pub fn mono_to_rgb(raw: &[u8]) -> Vec<u8> {
    raw.iter().flat_map(|&v| [v, v, v]).collect()
}

/// RGB pixels of a `layout` image, or why not.
pub fn to_rgb(
    raw: &[u8],
    width: usize,
    height: usize,
    layout: PixelLayout,
) -> Result<Vec<u8>, String> {
    let want = width * height * layout.bytes_per_pixel();
    if raw.len() < want {
        return Err(format!(
            "a {width}×{height} {layout:?} image needs {want} bytes, the camera sent {}",
            raw.len()
        ));
    }
    let raw = &raw[..want];
    Ok(match layout {
        PixelLayout::Mono8 => mono_to_rgb(raw),
        PixelLayout::Bayer8(b) => debayer(raw, width, height, b),
        PixelLayout::Rgb8 => raw.to_vec(),
    })
}

/// The centre `w`×`h` of an RGB image (odd margins leave the extra column
/// or row on the right or bottom).
pub fn crop_centre(rgb: &[u8], width: usize, height: usize, w: usize, h: usize) -> Vec<u8> {
    let (x0, y0) = ((width - w) / 2, (height - h) / 2);
    let mut out = Vec::with_capacity(w * h * 3);
    for y in y0..y0 + h {
        out.extend_from_slice(&rgb[(y * width + x0) * 3..(y * width + x0 + w) * 3]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_uniform_colour_survives_demosaicing() {
        // An RGGB mosaic of a flat (200, 100, 50) scene.
        let (w, h) = (6, 4);
        let raw: Vec<u8> = (0..w * h)
            .map(|i| [200, 100, 100, 50][(i % w) % 2 + 2 * ((i / w) % 2)])
            .collect();
        let rgb = debayer(&raw, w, h, Bayer::Rggb);
        for p in rgb.chunks(3) {
            assert_eq!(p, [200, 100, 50]);
        }
    }

    #[test]
    fn a_missing_colour_is_the_mean_of_its_neighbours() {
        // 3×3 RGGB: at the centre (1,1), a blue pixel, red is the mean of
        // the four corners (0,0), (2,0), (0,2), (2,2) and green of the
        // four edges.
        let raw = [10, 1, 30, 2, 99, 4, 50, 5, 70];
        let rgb = debayer(&raw, 3, 3, Bayer::Rggb);
        let centre = &rgb[4 * 3..5 * 3];
        assert_eq!(centre, [40, 3, 99]);
    }

    #[test]
    fn the_filter_layouts_differ_where_they_should() {
        assert_eq!(filter_colour(Bayer::Rggb, 0, 0), 0);
        assert_eq!(filter_colour(Bayer::Bggr, 0, 0), 2);
        assert_eq!(filter_colour(Bayer::Grbg, 1, 0), 0);
        assert_eq!(filter_colour(Bayer::Gbrg, 0, 1), 0);
    }

    #[test]
    fn the_search_cameras_region_is_cropped_to_its_centre_square() {
        let (w, h) = (264, 224);
        let rgb: Vec<u8> = (0..w * h).flat_map(|i| [(i % w) as u8, 0, 0]).collect();
        let c = crop_centre(&rgb, w, h, 224, 224);
        assert_eq!(c.len(), 224 * 224 * 3);
        // 20 columns off each side.
        assert_eq!(c[0], 20);
        assert_eq!(c[(224 - 1) * 3], 243);
    }

    #[test]
    fn short_images_and_unknown_formats_are_refused() {
        assert!(to_rgb(&[0; 10], 4, 4, PixelLayout::Mono8).is_err());
        assert_eq!(
            PixelLayout::from_name("BayerRG8"),
            Some(PixelLayout::Bayer8(Bayer::Rggb))
        );
        assert_eq!(PixelLayout::from_name("YUV422"), None);
    }
}
