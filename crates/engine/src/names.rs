//! Enums with one string form: [`named_enum!`](crate::named_enum) writes each variant's
//! name once, and derives from it the serde form, `as_str`, `Display` and `FromStr`, so
//! that JSON, the database, the command line and the APIs spell a phase or a status alike.

/// A name that is not one of an enum's names: what was given and what is accepted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("must be one of {}; got {given:?}", expected.join(", "))]
pub struct UnknownName {
    /// The text that did not match.
    pub given: String,
    /// The accepted names, in declaration order.
    pub expected: &'static [&'static str],
}

/// An enum of unit variants whose string form is written once, beside each variant:
///
/// ```
/// use serde::{Deserialize, Serialize};
///
/// meshdeploy_engine::named_enum! {
///     /// A colour.
///     #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
///     pub enum Colour {
///         /// Red.
///         Red => "red",
///         /// Dark blue.
///         DarkBlue => "dark_blue",
///     }
/// }
///
/// assert_eq!(Colour::DarkBlue.as_str(), "dark_blue");
/// assert_eq!("red".parse::<Colour>(), Ok(Colour::Red));
/// assert_eq!(serde_json::to_string(&Colour::DarkBlue).unwrap(), "\"dark_blue\"");
/// assert_eq!(Colour::NAMES, ["red", "dark_blue"]);
/// let e = "green".parse::<Colour>().unwrap_err();
/// assert_eq!(e.to_string(), "must be one of red, dark_blue; got \"green\"");
/// ```
///
/// The enum must derive serde's traits itself (the macro adds `#[serde(rename = ...)]` to
/// each variant, so serde's form is the written one); `ALL` lists the variants and `NAMES`
/// their names, in declaration order.
#[macro_export]
macro_rules! named_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident {
            $( $(#[$variant_meta:meta])* $variant:ident => $text:literal ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        $vis enum $name {
            $( $(#[$variant_meta])* #[serde(rename = $text)] $variant, )+
        }

        impl $name {
            /// Every variant, in declaration order.
            pub const ALL: [Self; [$($text),+].len()] = [$(Self::$variant),+];
            /// Every variant's name, in declaration order.
            pub const NAMES: [&'static str; [$($text),+].len()] = [$($text),+];

            /// The name: the serde form, the database text and the API string.
            pub const fn as_str(self) -> &'static str {
                match self {
                    $( Self::$variant => $text, )+
                }
            }
        }

        impl ::std::fmt::Display for $name {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl ::std::str::FromStr for $name {
            type Err = $crate::names::UnknownName;
            fn from_str(s: &str) -> ::std::result::Result<Self, Self::Err> {
                Self::ALL
                    .into_iter()
                    .find(|v| v.as_str() == s)
                    .ok_or_else(|| $crate::names::UnknownName {
                        given: s.to_string(),
                        expected: &Self::NAMES,
                    })
            }
        }
    };
}
