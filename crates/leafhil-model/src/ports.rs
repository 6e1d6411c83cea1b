//! Port tables: each model declares its ports once, in a `const` table whose indices are
//! generated from that same declaration.
//!
//! Owns [`PortDecl`] and the `port_table!` macro. A model writes `o[out::SEAT_FX]` and
//! publishes `out::TABLE` as its port list, so the index a step writes and the name a DBC map
//! binds are one line of source and cannot drift apart; adding a port renumbers everything
//! after it at compile time. Nothing here knows a model: it only turns declarations into
//! constants.

/// One port as its model declares it. Names are static so the table is a `const`; an
/// assembly that prefixes parts builds owned [`super::Port`]s from these.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PortDecl {
    /// Dotted port name.
    pub name: &'static str,
    /// Unit.
    pub unit: &'static str,
    /// One line for a person.
    pub doc: &'static str,
}

/// Declares a port table module: `NAME = "port.name", "unit", "doc";` per port gives
/// `pub const NAME: usize` (its index, in declaration order), `COUNT` and `TABLE`.
macro_rules! port_table {
    ($(#[$meta:meta])* $vis:vis mod $module:ident {
        $( $id:ident = $name:literal, $unit:literal, $doc:expr; )*
    }) => {
        $(#[$meta])*
        $vis mod $module {
            #[allow(non_camel_case_types, clippy::upper_case_acronyms, dead_code)]
            #[repr(usize)]
            enum Index { $($id,)* __Count }
            $( #[doc = concat!("`", $name, "` \\[", $unit, "\\]: its index.")] pub const $id: usize = Index::$id as usize; )*
            /// Number of ports in the table.
            pub const COUNT: usize = Index::__Count as usize;
            /// The ports, in index order.
            pub const TABLE: [$crate::ports::PortDecl; COUNT] = [
                $( $crate::ports::PortDecl { name: $name, unit: $unit, doc: $doc }, )*
            ];
        }
    };
}
pub(crate) use port_table;

/// `true` when no two ports of the table share a name (checked for every model in tests: a
/// duplicate would make name lookup bind the first and silently ignore the second).
pub fn names_unique(table: &[PortDecl]) -> bool {
    table
        .iter()
        .enumerate()
        .all(|(i, a)| table[..i].iter().all(|b| b.name != a.name))
}

#[cfg(test)]
mod tests {
    use super::*;

    port_table! {
        mod demo {
            A = "a.x_mm", "mm", "first";
            B = "b.fz_n", "N", "second";
            C = "c", "", "third";
        }
    }

    #[test]
    fn indices_follow_declaration_order() {
        assert_eq!((demo::A, demo::B, demo::C, demo::COUNT), (0, 1, 2, 3));
        assert_eq!(demo::TABLE[demo::B].name, "b.fz_n");
        assert_eq!(demo::TABLE[demo::A].unit, "mm");
        assert!(names_unique(&demo::TABLE));
        let dup = [demo::TABLE[0], demo::TABLE[1], demo::TABLE[0]];
        assert!(!names_unique(&dup));
    }
}
