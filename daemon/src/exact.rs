//! Fixed-size arrays in config files that refuse a wrong length.
//!
//! toml 0.9 deserializes `[f64; 3]` from `[1, 2, 3, 4]` by taking the first
//! three numbers and dropping the rest without a word (serde's array
//! visitor stops after `N` elements and the toml deserializer does not
//! check for more). A workspace corner or a waypoint with a fourth number
//! is a typo, not a 3-vector, so every fixed-size array of a file goes
//! through here:
//!
//! ```ignore
//! #[serde(deserialize_with = "apprentice_daemon::exact::array")]
//! pub workspace_max_m: [f64; 3],
//! ```
//!
//! The error is serde's `invalid length`, which toml reports with the key
//! and the line.

use serde::de::{Deserialize, Deserializer, Error};

/// `N` elements, exactly.
struct Exactly(usize);

impl serde::de::Expected for Exactly {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "an array of exactly {} numbers", self.0)
    }
}

fn sized<T, E: Error, const N: usize>(v: Vec<T>) -> Result<[T; N], E> {
    let n = v.len();
    v.try_into().map_err(|_| E::invalid_length(n, &Exactly(N)))
}

/// `[T; N]`, refusing any other length.
///
/// # Errors
/// The deserializer's error, or `invalid length`.
pub fn array<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    sized(Vec::<T>::deserialize(d)?)
}

/// `Option<[T; N]>` (with `#[serde(default)]`), refusing any other length.
///
/// # Errors
/// The deserializer's error, or `invalid length`.
pub fn option_array<'de, D, T, const N: usize>(d: D) -> Result<Option<[T; N]>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    Option::<Vec<T>>::deserialize(d)?.map(sized).transpose()
}

/// `Vec<[T; N]>`, refusing any inner length but `N`.
///
/// # Errors
/// The deserializer's error, or `invalid length`.
pub fn vec_of_arrays<'de, D, T, const N: usize>(d: D) -> Result<Vec<[T; N]>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    Vec::<Vec<T>>::deserialize(d)?
        .into_iter()
        .map(sized)
        .collect()
}

/// `[[T; C]; R]`, refusing any other shape.
///
/// # Errors
/// The deserializer's error, or `invalid length`.
pub fn matrix<'de, D, T, const R: usize, const C: usize>(d: D) -> Result<[[T; C]; R], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    let rows: Vec<[T; C]> = Vec::<Vec<T>>::deserialize(d)?
        .into_iter()
        .map(sized)
        .collect::<Result<_, _>>()?;
    sized(rows)
}

/// `Option<[[T; C]; R]>` (with `#[serde(default)]`), refusing any other
/// shape.
///
/// # Errors
/// The deserializer's error, or `invalid length`.
pub fn option_matrix<'de, D, T, const R: usize, const C: usize>(
    d: D,
) -> Result<Option<[[T; C]; R]>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    match Option::<Vec<Vec<T>>>::deserialize(d)? {
        None => Ok(None),
        Some(rows) => {
            let rows: Vec<[T; C]> = rows.into_iter().map(sized).collect::<Result<_, _>>()?;
            sized(rows).map(Some)
        }
    }
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Shapes {
        #[serde(deserialize_with = "super::array")]
        p_m: [f64; 3],
        #[serde(default, deserialize_with = "super::option_array")]
        end_m: Option<[f64; 2]>,
        #[serde(deserialize_with = "super::vec_of_arrays")]
        points_m: Vec<[f64; 3]>,
        #[serde(deserialize_with = "super::matrix")]
        t: [[f64; 2]; 2],
        #[serde(default, deserialize_with = "super::option_matrix")]
        theta: Option<[[f64; 2]; 2]>,
    }

    const GOOD: &str = "p_m = [1.0, 2.0, 3.0]\nend_m = [1.0, 2.0]\npoints_m = [[1.0, 2.0, 3.0]]\nt = [[1.0, 0.0], [0.0, 1.0]]\ntheta = [[1.0, 0.0], [0.0, 1.0]]\n";

    fn parse(text: &str) -> Result<Shapes, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    #[test]
    fn right_shapes_parse_and_optional_ones_may_be_left_out() {
        let s = parse(GOOD).unwrap();
        assert_eq!(s.p_m, [1.0, 2.0, 3.0]);
        assert_eq!(s.end_m, Some([1.0, 2.0]));
        assert_eq!(s.points_m, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(s.t, [[1.0, 0.0], [0.0, 1.0]]);
        assert_eq!(s.theta, Some([[1.0, 0.0], [0.0, 1.0]]));
        let s =
            parse("p_m = [1.0, 2.0, 3.0]\npoints_m = []\nt = [[1.0, 0.0], [0.0, 1.0]]\n").unwrap();
        assert_eq!((s.end_m, s.theta), (None, None));
    }

    #[test]
    fn an_extra_or_a_missing_number_is_refused_with_its_key_and_line() {
        for (from, to, key, line) in [
            (
                "p_m = [1.0, 2.0, 3.0]",
                "p_m = [1.0, 2.0, 3.0, 4.0]",
                "p_m",
                1,
            ),
            ("end_m = [1.0, 2.0]", "end_m = [1.0, 2.0, 3.0]", "end_m", 2),
            (
                "points_m = [[1.0, 2.0, 3.0]]",
                "points_m = [[1.0, 2.0]]",
                "points_m",
                3,
            ),
            (
                "t = [[1.0, 0.0], [0.0, 1.0]]",
                "t = [[1.0, 0.0, 9.0], [0.0, 1.0]]",
                "t",
                4,
            ),
            ("t = [[1.0, 0.0], [0.0, 1.0]]", "t = [[1.0, 0.0]]", "t", 4),
            (
                "theta = [[1.0, 0.0], [0.0, 1.0]]",
                "theta = [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]",
                "theta",
                5,
            ),
        ] {
            let e = parse(&GOOD.replace(from, to)).unwrap_err();
            assert!(e.contains("invalid length"), "{to}: {e}");
            assert!(e.contains(&format!("line {line}")), "{to}: {e}");
            assert!(e.contains(key), "{to}: {e}");
        }
    }
}
