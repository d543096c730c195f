//! [`code_enum!`]: the one way refsense declares an enum of numeric codes with names (the
//! payloads' stages, gestures, game states and decision sources here; the wire enums of
//! `refsense-spl`).

/// Declares an enum of codes with a given `repr` and, on it, `ALL` (every value in declaration
/// order), `from_code`, `code` and `name` (the word used in logs and JSON):
///
/// ```
/// refsense_msgs::code_enum!(
///     /// A traffic light.
///     pub enum Light: u8 {
///         Red = 0 => "red",
///         /// Between the two.
///         Amber = 1 => "amber",
///     }
/// );
/// assert_eq!(Light::from_code(1), Some(Light::Amber));
/// assert_eq!(Light::Amber.name(), "amber");
/// assert_eq!(Light::ALL, [Light::Red, Light::Amber]);
/// ```
#[macro_export]
macro_rules! code_enum {
    (
        $(#[$m:meta])*
        $vis:vis enum $name:ident: $repr:ident {
            $($(#[$vm:meta])* $variant:ident = $code:literal => $word:literal),+ $(,)?
        }
    ) => {
        $(#[$m])*
        #[repr($repr)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        $vis enum $name { $($(#[$vm])* $variant = $code),+ }

        impl $name {
            /// Every value, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            pub fn from_code(code: $repr) -> Option<$name> {
                match code { $($code => Some($name::$variant),)+ _ => None }
            }

            pub fn code(self) -> $repr {
                self as $repr
            }

            /// The name used in logs and JSON.
            pub fn name(self) -> &'static str {
                match self { $($name::$variant => $word),+ }
            }
        }
    };
}
