//! Named choices — fitness functions, velocity and limit modes, angle and root modes,
//! backends: one list of names per enum, used alike by the command line (the binary builds its
//! parsers from it), manifests, result files and reports. The library has no CLI dependency.

/// An enum whose variants have fixed names.
pub trait Choice: Sized + Copy + PartialEq + 'static {
    /// Every variant, in the order they are documented.
    const ALL: &'static [Self];

    /// The name used on the command line, in files and in reports.
    fn name(self) -> &'static str;

    /// The variant called `name` (ASCII case-insensitive), or an error listing the names.
    fn parse(name: &str) -> Result<Self, String> {
        Self::ALL
            .iter()
            .copied()
            .find(|v| v.name().eq_ignore_ascii_case(name.trim()))
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|v| v.name()).collect();
                format!("`{name}` is not one of: {}", names.join(", "))
            })
    }
}

/// Implements [`Choice`] for an enum from `Variant => "name"` pairs.
macro_rules! choice {
    ($t:ty { $($v:ident => $n:literal),+ $(,)? }) => {
        impl $crate::choice::Choice for $t {
            const ALL: &'static [Self] = &[$(<$t>::$v),+];
            fn name(self) -> &'static str {
                match self {
                    $(<$t>::$v => $n),+
                }
            }
        }
    };
}
pub(crate) use choice;
