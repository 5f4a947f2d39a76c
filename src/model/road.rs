//! The road table (DESIGN §3.2): parse (CSV `distance_m,height_m`), interpolate, and the
//! segment walk that the preview controller integrates over.

use std::path::Path;

/// The CSV header every road table starts with.
pub const HEADER: &str = "distance_m,height_m";

/// A piecewise-linear road profile `y(x)`; outside the table the end heights hold.
#[derive(Debug, Clone, PartialEq)]
pub struct Road {
    distance: Vec<f64>,
    height: Vec<f64>,
    // Cached per segment so that the step path never divides: slope[k] belongs to
    // [distance[k], distance[k+1]].
    slope: Vec<f64>,
    // Per breakpoint: slope to the right minus slope to the left (0 outside the table).
    slope_change: Vec<f64>,
}

impl Road {
    /// A flat road (height 0 everywhere).
    pub fn flat() -> Self {
        Self::from_validated(vec![0.0, 1.0], vec![0.0, 0.0])
    }

    // Only for tables already known to be finite, strictly increasing and at least 2 long.
    fn from_validated(distance: Vec<f64>, height: Vec<f64>) -> Self {
        let slope = distance
            .windows(2)
            .zip(height.windows(2))
            .map(|(d, h)| (h[1] - h[0]) / (d[1] - d[0]))
            .collect::<Vec<f64>>();
        let n = distance.len();
        let slope_change = (0..n)
            .map(|i| {
                let right = if i + 1 < n { slope[i] } else { 0.0 };
                let left = if i > 0 { slope[i - 1] } else { 0.0 };
                right - left
            })
            .collect();
        Self {
            distance,
            height,
            slope,
            slope_change,
        }
    }

    /// A road from grid rows (generated roads): Err unless at least 2 rows, all finite, with
    /// strictly increasing distances.
    pub fn from_grid(distance: Vec<f64>, height: Vec<f64>) -> Result<Self, String> {
        let ok = distance.len() >= 2
            && distance.len() == height.len()
            && distance.iter().chain(&height).all(|v| v.is_finite())
            && distance.windows(2).all(|d| d[1] > d[0]);
        if !ok {
            return Err(
                "a road grid needs at least 2 finite rows with increasing distances".into(),
            );
        }
        Ok(Self::from_validated(distance, height))
    }

    /// The paper's bump: `y = 0.1·sin(π·(x − 1)/0.6)` m on 1.0 ≤ x ≤ 1.6 m, sampled every
    /// 1 mm, flat 0 elsewhere (rows at 0 m and a far end at 1000 m).
    pub fn paper_bump() -> Self {
        let mut distance = Vec::with_capacity(603);
        let mut height = Vec::with_capacity(603);
        distance.push(0.0);
        height.push(0.0);
        for i in 0..=600u32 {
            // (1000 + i)/1000 is the double nearest the decimal "1.xyz", so the CSV written
            // with `{}` reads back bit-identical.
            distance.push(f64::from(1000 + i) / 1000.0);
            // sin(0) and sin(π) are exactly 0; the rounded π would leave 1.2e-17 m.
            let h = if i == 0 || i == 600 {
                0.0
            } else {
                0.1 * (std::f64::consts::PI * f64::from(i) / 600.0).sin()
            };
            height.push(h);
        }
        distance.push(1000.0);
        height.push(0.0);
        Self::from_validated(distance, height)
    }

    /// The table as CSV text that [`Road::parse`] reads back exactly, with a `#` comment line.
    pub fn to_csv(&self, comment: &str) -> String {
        let mut s = String::new();
        for line in comment.lines() {
            s.push_str("# ");
            s.push_str(line);
            s.push('\n');
        }
        s.push_str(HEADER);
        s.push('\n');
        for (d, h) in self.distance.iter().zip(&self.height) {
            s.push_str(&format!("{d},{h}\n"));
        }
        s
    }

    /// Parses CSV text; `origin` names the file in error messages ("file:line: what").
    pub fn parse(text: &str, origin: &str) -> Result<Self, String> {
        let mut header_seen = false;
        let mut distance: Vec<f64> = Vec::new();
        let mut height: Vec<f64> = Vec::new();
        let mut last_line = 0;
        for (index, raw) in text.lines().enumerate() {
            let line_no = index + 1;
            last_line = line_no;
            // A UTF-8 byte-order mark is what spreadsheet exports put before the header.
            let line = if index == 0 {
                raw.trim_start_matches('\u{feff}')
            } else {
                raw
            }
            .trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            if !header_seen {
                let fields: Vec<&str> = line.split(',').map(str::trim).collect();
                if fields != ["distance_m", "height_m"] {
                    return Err(format!(
                        "{origin}:{line_no}: header is \"{line}\", expected \"{HEADER}\""
                    ));
                }
                header_seen = true;
                continue;
            }
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != 2 {
                return Err(format!(
                    "{origin}:{line_no}: {} columns, expected 2 (distance_m,height_m)",
                    fields.len()
                ));
            }
            let mut values = [0.0; 2];
            for (value, (field, name)) in values
                .iter_mut()
                .zip(fields.iter().zip(["distance_m", "height_m"]))
            {
                let v: f64 = field.parse().map_err(|_| {
                    format!("{origin}:{line_no}: {name} \"{field}\" is not a number")
                })?;
                if !v.is_finite() {
                    return Err(format!("{origin}:{line_no}: {name} {field} is not finite"));
                }
                *value = v;
            }
            if let Some(&previous) = distance.last()
                && values[0] <= previous
            {
                return Err(format!(
                    "{origin}:{line_no}: distance_m {} does not increase (previous row {previous})",
                    values[0]
                ));
            }
            // Rows a few ulps apart would give an infinite slope, rows ~1e308 apart an infinite
            // segment length (slope 0, and 0·∞ = NaN heights): either poisons the step path.
            if let Some(&d0) = distance.last()
                && !(values[0] - d0).is_finite()
            {
                return Err(format!(
                    "{origin}:{line_no}: the distance from the previous row overflows (rows too far apart)"
                ));
            }
            if let (Some(&d0), Some(&h0)) = (distance.last(), height.last())
                && !((values[1] - h0) / (values[0] - d0)).is_finite()
            {
                return Err(format!(
                    "{origin}:{line_no}: the slope from the previous row is not finite (rows too close)"
                ));
            }
            distance.push(values[0]);
            height.push(values[1]);
        }
        if !header_seen {
            return Err(format!("{origin}: empty road table"));
        }
        if distance.len() < 2 {
            return Err(format!(
                "{origin}:{last_line}: {} data row(s), a road table needs at least 2",
                distance.len()
            ));
        }
        Ok(Self::from_validated(distance, height))
    }

    /// Reads and parses a road table file; Err names the file when it cannot be read.
    pub fn load(path: &Path) -> Result<Self, String> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{origin}: cannot read road table: {e}"))?;
        Self::parse(&text, &origin)
    }

    /// Breakpoint distances, strictly increasing, m.
    pub fn distances(&self) -> &[f64] {
        &self.distance
    }

    /// Breakpoint heights, m.
    pub fn heights(&self) -> &[f64] {
        &self.height
    }

    /// Segment slopes (m/m): entry k is the slope on `[distances[k], distances[k+1]]`.
    pub fn slopes(&self) -> &[f64] {
        &self.slope
    }

    /// Per breakpoint, y′ just right of it minus y′ just left of it (m/m), with the flat
    /// continuation outside the table.
    pub fn slope_changes(&self) -> &[f64] {
        &self.slope_change
    }

    /// Index k of the segment [d_k, d_{k+1}) holding x (m), or None outside the table.
    pub fn segment_index(&self, x: f64) -> Option<usize> {
        let n = self.distance.len();
        // NaN fails both comparisons and so lands outside.
        if !(x >= self.distance[0] && x < self.distance[n - 1]) {
            return None;
        }
        Some(self.distance.partition_point(|&d| d <= x) - 1)
    }

    /// [`Road::segment_index`], first trying the segment `hint` and the one after it (a wheel
    /// moves on by less than a segment in most steps), so most lookups skip the search.
    pub fn segment_index_near(&self, x: f64, hint: usize) -> Option<usize> {
        let d = &self.distance;
        for k in [hint, hint + 1] {
            if let (Some(&a), Some(&b)) = (d.get(k), d.get(k + 1))
                && a <= x
                && x < b
            {
                return Some(k);
            }
        }
        self.segment_index(x)
    }

    /// Height y(x) (m) and slope y′(x) (m/m) at distance x (m). At a breakpoint the slope is
    /// the one of the segment that starts there; outside the table the end heights hold with
    /// slope 0.
    pub fn height_and_slope(&self, x: f64) -> (f64, f64) {
        match self.segment_index(x) {
            Some(k) => {
                let s = self.slope[k];
                (self.height[k] + s * (x - self.distance[k]), s)
            }
            None if x < self.distance[0] => (self.height[0], 0.0),
            None => (self.height[self.height.len() - 1], 0.0),
        }
    }

    /// Segments (a, b, slope) of the table overlapping [lo, hi] (m), clipped to it, in order;
    /// parts outside the table (slope 0) are not listed. Allocates nothing.
    pub fn segments_within(&self, lo: f64, hi: f64) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
        let n = self.distance.len();
        let first = if lo < self.distance[0] {
            0
        } else {
            // The first segment whose end lies beyond lo; n − 1 (none) when lo is past the end.
            self.distance
                .partition_point(|&d| d <= lo)
                .saturating_sub(1)
        };
        (first..n - 1)
            .take_while(move |&k| self.distance[k] < hi)
            .map(move |k| {
                (
                    self.distance[k].max(lo),
                    self.distance[k + 1].min(hi),
                    self.slope[k],
                )
            })
            .filter(|&(a, b, _)| b > a)
    }

    /// The first and last breakpoint (m) where the slope changes, counting the flat
    /// continuation outside the table; None if the road is flat everywhere. Bounds the region
    /// that Model Exchange event indicators must watch.
    pub fn rough_region(&self) -> Option<(f64, f64)> {
        let n = self.distance.len();
        let slope_left = |i: usize| if i == 0 { 0.0 } else { self.slope[i - 1] };
        let slope_right = |i: usize| if i == n - 1 { 0.0 } else { self.slope[i] };
        // Colinear breakpoints give slopes equal up to rounding; those are not kinks.
        let kink = |i: usize| {
            let (l, r) = (slope_left(i), slope_right(i));
            self.slope_change[i].abs() > 1e-12 * (l.abs() + r.abs())
        };
        let first = (0..n).find(|&i| kink(i))?;
        let last = (0..n).rev().find(|&i| kink(i))?;
        Some((self.distance[first], self.distance[last]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BUMP_CSV: &str = include_str!("../../resources/bump_road.csv");

    fn err(text: &str) -> String {
        Road::parse(text, "road.csv").unwrap_err()
    }

    #[test]
    fn checked_in_bump_equals_paper_bump() {
        let parsed = Road::parse(BUMP_CSV, "resources/bump_road.csv").unwrap();
        assert_eq!(parsed, Road::paper_bump());
        assert_eq!(parsed.distances().len(), 603);
        assert_eq!(parsed.rough_region(), Some((1.0, 1.6)));
    }

    #[test]
    fn checked_in_bump_is_what_to_csv_writes() {
        // Regenerating the file must reproduce it byte for byte.
        assert_eq!(Road::paper_bump().to_csv(BUMP_COMMENT), BUMP_CSV);
    }

    /// The comment line of resources/bump_road.csv.
    const BUMP_COMMENT: &str = "The paper's bump: y = 0.1*sin(pi*(x - 1.0)/0.6) m for 1.0 <= x <= 1.6 m, \
                                else 0; sampled every 1 mm (halfcar-fmu, DESIGN 3.2)";

    #[test]
    fn bump_interpolation_is_within_the_linear_interpolation_bound() {
        // |y − p1| ≤ max|y″|·h²/8 with max|y″| = 0.1·(π/0.6)², h = 1 mm: 3.43e-8 m. Slopes of
        // chords differ from y′ by at most max|y″|·h/2 (mean value theorem on the chord).
        let road = Road::paper_bump();
        let w = std::f64::consts::PI / 0.6;
        let h = 1e-3;
        let bound = 0.1 * w * w * h * h / 8.0;
        let slope_bound = 0.1 * w * w * h / 2.0;
        let mut worst: f64 = 0.0;
        for j in 0..=60_000 {
            let x = 0.99 + j as f64 * 0.62 / 60_000.0;
            let (y, s) = road.height_and_slope(x);
            let (exact, exact_slope) = if (1.0..=1.6).contains(&x) {
                (0.1 * (w * (x - 1.0)).sin(), 0.1 * w * (w * (x - 1.0)).cos())
            } else {
                (0.0, 0.0)
            };
            // 1e-15 m covers the rounding of the breakpoint distances themselves.
            assert!(
                (y - exact).abs() <= bound + 1e-15,
                "x = {x}: {y} vs {exact}"
            );
            if (1.0..1.6).contains(&x) {
                assert!(
                    (s - exact_slope).abs() <= slope_bound + 1e-12,
                    "slope at {x}"
                );
            }
            worst = worst.max((y - exact).abs());
        }
        // The bound is attained at mid-segments near the crest: the check is not vacuous.
        assert!(worst > 0.9 * bound, "worst {worst} vs bound {bound}");
    }

    #[test]
    fn interpolation_and_end_holds() {
        let road = Road::parse("distance_m,height_m\n0,1\n2,3\n4,-1\n", "t").unwrap();
        assert_eq!(road.height_and_slope(-5.0), (1.0, 0.0));
        assert_eq!(road.height_and_slope(0.0), (1.0, 1.0));
        assert_eq!(road.height_and_slope(1.5), (2.5, 1.0));
        assert_eq!(road.height_and_slope(2.0), (3.0, -2.0));
        assert_eq!(road.height_and_slope(3.0), (1.0, -2.0));
        assert_eq!(road.height_and_slope(4.0), (-1.0, 0.0));
        assert_eq!(road.height_and_slope(1e9), (-1.0, 0.0));
        assert_eq!(road.height_and_slope(f64::NAN).1, 0.0);
        assert_eq!(road.rough_region(), Some((0.0, 4.0)));
        assert_eq!(road.slope_changes(), &[1.0, -3.0, 2.0]);
    }

    #[test]
    fn segments_within_clips_to_the_window() {
        let road = Road::parse("distance_m,height_m\n0,0\n1,1\n2,1\n3,0\n", "t").unwrap();
        let got: Vec<_> = road.segments_within(0.5, 2.5).collect();
        assert_eq!(
            got,
            vec![(0.5, 1.0, 1.0), (1.0, 2.0, 0.0), (2.0, 2.5, -1.0)]
        );
        let got: Vec<_> = road.segments_within(-3.0, 0.25).collect();
        assert_eq!(got, vec![(0.0, 0.25, 1.0)]);
        assert_eq!(road.segments_within(3.0, 9.0).count(), 0);
        assert_eq!(road.segments_within(-9.0, 0.0).count(), 0);
        assert_eq!(road.segments_within(1.0, 1.0).count(), 0);
    }

    #[test]
    fn comments_blank_lines_spaces_and_crlf_are_accepted() {
        let text = "\u{feff}# a comment\r\n\r\n distance_m , height_m \r\n# mid\r\n0, 0\r\n\r\n1 ,2e-3\r\n";
        let road = Road::parse(text, "t").unwrap();
        assert_eq!(road.distances(), &[0.0, 1.0]);
        assert_eq!(road.heights(), &[0.0, 2e-3]);
    }

    #[test]
    fn straight_flat_road_has_no_rough_region() {
        assert_eq!(Road::flat().rough_region(), None);
        let road = Road::parse("distance_m,height_m\n0,0.5\n1,0.5\n7,0.5\n", "t").unwrap();
        assert_eq!(road.rough_region(), None);
    }

    #[test]
    fn empty_tables_are_rejected() {
        assert_eq!(err(""), "road.csv: empty road table");
        assert_eq!(err("# only a comment\n\n"), "road.csv: empty road table");
    }

    #[test]
    fn wrong_header_is_rejected() {
        let e = err("# c\ndistance,height\n0,0\n1,0\n");
        assert!(e.starts_with("road.csv:2: header"), "{e}");
        // A table without a header: the first row is taken for one and named.
        let e = err("0,0\n1,0\n");
        assert!(e.starts_with("road.csv:1: header"), "{e}");
    }

    #[test]
    fn wrong_column_count_is_rejected() {
        let e = err("distance_m,height_m\n0,0\n1,0,5\n");
        assert!(e.starts_with("road.csv:3: 3 columns"), "{e}");
        let e = err("distance_m,height_m\n0\n1,0\n");
        assert!(e.starts_with("road.csv:2: 1 columns"), "{e}");
    }

    #[test]
    fn non_numeric_is_rejected() {
        let e = err("distance_m,height_m\n0,0\n1,abc\n");
        assert!(
            e.starts_with("road.csv:3: height_m \"abc\" is not a number"),
            "{e}"
        );
        let e = err("distance_m,height_m\n,0\n1,0\n");
        assert!(
            e.starts_with("road.csv:2: distance_m \"\" is not a number"),
            "{e}"
        );
    }

    #[test]
    fn non_finite_is_rejected() {
        for (text, line, what) in [
            ("distance_m,height_m\n0,NaN\n1,0\n", 2, "height_m"),
            ("distance_m,height_m\n0,0\ninf,0\n", 3, "distance_m"),
            ("distance_m,height_m\n0,0\n1,-infinity\n", 3, "height_m"),
            ("distance_m,height_m\n0,0\n1,1e999\n", 3, "height_m"),
        ] {
            let e = err(text);
            assert!(e.starts_with(&format!("road.csv:{line}: {what}")), "{e}");
            assert!(e.ends_with("is not finite"), "{e}");
        }
    }

    #[test]
    fn non_increasing_distance_is_rejected() {
        let e = err("distance_m,height_m\n0,0\n1,0\n1,0.1\n");
        assert!(
            e.starts_with("road.csv:4: distance_m 1 does not increase"),
            "{e}"
        );
        let e = err("distance_m,height_m\n0,0\n2,0\n# c\n1.5,0\n");
        assert!(
            e.starts_with("road.csv:5: distance_m 1.5 does not increase"),
            "{e}"
        );
    }

    #[test]
    fn infinite_slope_is_rejected() {
        let e = err("distance_m,height_m\n0,0\n1e-320,1e300\n");
        assert!(
            e.starts_with("road.csv:3: the slope from the previous row is not finite"),
            "{e}"
        );
    }

    #[test]
    fn overflowing_segment_length_is_rejected() {
        // Found by fuzz/fuzz_targets/road_parse.rs: 1.7e308 − (−1.7e308) = ∞ gave slope 0 and
        // height_and_slope(1.7e308) = 0 + 0·∞ = NaN.
        let e = err("distance_m,height_m\n-1.7e308,0\n1.7e308,1\n");
        assert!(
            e.starts_with("road.csv:3: the distance from the previous row overflows"),
            "{e}"
        );
        let road = Road::parse("distance_m,height_m\n-8e307,0\n8e307,1\n", "t").unwrap();
        // Just below the overflow, heights stay finite (and near the chord).
        let (y, slope) = road.height_and_slope(0.0);
        assert!((y - 0.5).abs() < 1e-12 && slope > 0.0, "({y}, {slope})");
    }

    #[test]
    fn fewer_than_two_rows_is_rejected() {
        let e = err("distance_m,height_m\n0,0\n");
        assert!(e.starts_with("road.csv:2: 1 data row(s)"), "{e}");
        let e = err("distance_m,height_m\n");
        assert!(e.starts_with("road.csv:1: 0 data row(s)"), "{e}");
    }

    #[test]
    fn load_names_the_missing_file() {
        let path = Path::new("/nonexistent/dir/no_such_road.csv");
        let e = Road::load(path).unwrap_err();
        assert!(
            e.starts_with("/nonexistent/dir/no_such_road.csv: cannot read road table"),
            "{e}"
        );
    }

    #[test]
    fn load_reads_the_checked_in_file() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("resources/bump_road.csv");
        assert_eq!(Road::load(&path).unwrap(), Road::paper_bump());
        let e = Road::load(&std::env::temp_dir()).unwrap_err();
        assert!(e.contains("cannot read road table"), "{e}");
    }
}
