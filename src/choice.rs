//! Named choices: the closed sets of values that the command line, the Python module and files
//! name by a word (a unit, an ICP method, a patient position). The names live with the types in
//! the library, so neither the library nor the Python module needs the command line's parser;
//! the CLI makes its possible values from [`Choice::CHOICES`].

use crate::{Error, Result};

/// A type whose values are chosen by name.
pub trait Choice: Copy + PartialEq + Send + Sync + 'static {
    /// Every value with its name and a line of help, in the order help lists them.
    const CHOICES: &'static [(Self, &'static str, &'static str)];
}

/// The name of `value` (as the CLI, the Python module and camreg's files write it).
pub fn name_of<T: Choice>(value: T) -> &'static str {
    T::CHOICES.iter().find(|c| c.0 == value).map_or("", |c| c.1)
}

/// The value named `s` (ASCII case ignored); the error names the setting (`what`) and the
/// choices.
pub fn parse<T: Choice>(s: &str, what: &str) -> Result<T> {
    T::CHOICES
        .iter()
        .find(|c| c.1.eq_ignore_ascii_case(s))
        .map(|c| c.0)
        .ok_or_else(|| {
            let names: Vec<&str> = T::CHOICES.iter().map(|c| c.1).collect();
            Error::invalid(what, format!("{s:?}: expected one of {}", names.join(", ")))
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::Unit;
    use crate::register::icp::Method;

    #[test]
    fn names_round_trip_and_a_wrong_one_lists_the_choices() {
        assert_eq!(parse::<Unit>("MM", "unit").unwrap(), Unit::Mm);
        assert_eq!(name_of(Method::PointToPlane), "point-to-plane");
        for &(v, name, _) in Method::CHOICES {
            assert_eq!(parse::<Method>(name, "method").unwrap(), v);
        }
        let e = parse::<Method>("point-to-line", "method")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("method") && e.contains("point-to-point, point-to-plane"),
            "{e}"
        );
    }
}
