//! The spring's port tables against its axes.

use super::*;
use crate::ports::names_unique;

#[test]
fn port_tables_are_consistent() {
    assert!(names_unique(&inp::TABLE));
    assert!(names_unique(&out::TABLE));
    // Each axis reads and writes ports of its own name, in the unit its scale converts.
    for a in &AXES {
        let axis = inp::TABLE[a.mode].name.trim_end_matches(".mode");
        for (table, i) in [
            (&inp::TABLE[..], a.pos_in),
            (&inp::TABLE[..], a.force_in),
            (&out::TABLE[..], a.pos_out),
            (&out::TABLE[..], a.force_out),
        ] {
            assert!(table[i].name.starts_with(&format!("{axis}.")), "{axis}");
        }
        assert_eq!(inp::TABLE[a.pos_in].name, out::TABLE[a.pos_out].name);
        assert_eq!(inp::TABLE[a.force_in].name, out::TABLE[a.force_out].name);
        let unit = inp::TABLE[a.pos_in].unit;
        assert_eq!(a.pos_scale, if unit == "mm" { MM } else { MRAD }, "{axis}");
    }
}
