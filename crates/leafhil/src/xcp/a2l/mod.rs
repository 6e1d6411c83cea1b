//! The A2L file (ASAM MCD-2 MC 1.7.1) of a running model's XCP memory map, written with the
//! `a2lfile` crate: every port and runtime value a MEASUREMENT, every tunable a
//! CHARACTERISTIC with its limits, each at the address [`super::memory`] gives it, with a
//! COMPU_METHOD per unit. What a calibration tool needs to find the values; never built by
//! string concatenation. Its `IF_DATA XCP` (transports, protocol layer, DAQ) is [`ifdata`]'s.

pub mod ifdata;

use a2lfile::{
    A2lFile, AddrType, ByteOrder, ByteOrderEnum, Characteristic, CharacteristicType, CompuMethod,
    ConversionType, DataType, EcuAddress, FncValues, IndexMode, Measurement, ModCommon, Module,
    PhysUnit, Project, RecordLayout,
};

use super::memory::Region;
use crate::model::Model;

/// The record layout of every characteristic: one float64.
const RECORD_LAYOUT: &str = "leafhil.f64";

/// The COMPU_METHOD of a unit: identical conversion, named after the unit.
fn compu_name(unit: &str) -> String {
    let clean: String = unit
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if clean.is_empty() {
        "leafhil.cm.none".into()
    } else {
        format!("leafhil.cm.{clean}")
    }
}

/// A unit as A2L text: ASCII (`N·m` → `N*m`), since not every reader takes UTF-8.
fn ascii_unit(unit: &str) -> String {
    unit.replace('·', "*")
        .chars()
        .filter(char::is_ascii)
        .collect()
}

/// The A2L of `model`'s memory map: `module` names the MODULE (and the file a master looks
/// for by `GET_ID`), `runtime` the runtime values in order, `comment` the module's long
/// identifier, `xcp` how a master reaches the slave (the module's `IF_DATA XCP`).
pub fn build(
    module: &str,
    comment: &str,
    model: &dyn Model,
    runtime: &[String],
    xcp: &ifdata::XcpIfData,
) -> A2lFile {
    let mut project = Project::new("leafhil".into(), "leafhil HIL emulator".into());
    let mut m = Module::new(module.into(), comment.into());
    let mut common = ModCommon::new("leafhil XCP memory: float64, Intel byte order".into());
    common.byte_order = Some(ByteOrder::new(ByteOrderEnum::MsbLast));
    m.mod_common = Some(common);
    let mut rl = RecordLayout::new(RECORD_LAYOUT.into());
    rl.fnc_values = Some(FncValues::new(
        1,
        DataType::Float64Ieee,
        IndexMode::ColumnDir,
        AddrType::Direct,
    ));
    m.record_layout.push(rl);
    let mut units: Vec<&str> = model
        .inputs()
        .iter()
        .chain(model.outputs())
        .map(|p| p.unit)
        .chain(model.tunables().iter().map(|t| t.unit))
        .chain([""])
        .collect();
    units.sort_unstable();
    units.dedup();
    for u in units {
        m.compu_method.push(CompuMethod::new(
            compu_name(u),
            format!(
                "identical, in {}",
                if u.is_empty() {
                    "-".into()
                } else {
                    ascii_unit(u)
                }
            ),
            ConversionType::Identical,
            "%12.6".into(),
            ascii_unit(u),
        ));
    }
    let ports = [
        ("in", Region::Inputs, model.inputs()),
        ("out", Region::Outputs, model.outputs()),
    ];
    for (prefix, seg, list) in ports {
        for (i, p) in list.iter().enumerate() {
            let Some(addr) = seg.address(i) else { break };
            m.measurement.push(measurement(
                format!("{prefix}.{}", p.name),
                p.doc.into(),
                p.unit,
                addr,
            ));
        }
    }
    for (i, n) in runtime.iter().enumerate() {
        let Some(addr) = Region::Runtime.address(i) else {
            break;
        };
        m.measurement.push(measurement(
            format!("rt.{n}"),
            "the loop's runtime value (as a sent signal binds `@name`)".into(),
            "",
            addr,
        ));
    }
    for (i, t) in model.tunables().iter().enumerate() {
        let Some(addr) = Region::Tunables.address(i) else {
            break;
        };
        m.characteristic.push(Characteristic::new(
            format!("par.{}", t.name),
            t.doc.into(),
            CharacteristicType::Value,
            addr,
            RECORD_LAYOUT.into(),
            0.0,
            compu_name(t.unit),
            t.min,
            t.max,
        ));
    }
    m.if_data.extend(ifdata::build(xcp));
    project.module.push(m);
    let mut f = A2lFile::new(project);
    f.asap2_version = Some(a2lfile::Asap2Version::new(1, 71));
    f
}

fn measurement(name: String, doc: String, unit: &str, addr: u32) -> Measurement {
    // The limits a float64 port may take: the loop sends what the model computes.
    let mut m = Measurement::new(
        name,
        doc,
        DataType::Float64Ieee,
        compu_name(unit),
        0,
        0.0,
        -1e300,
        1e300,
    );
    m.ecu_address = Some(EcuAddress::new(addr));
    if !unit.is_empty() {
        m.phys_unit = Some(PhysUnit::new(ascii_unit(unit)));
    }
    m
}

/// [`build`] as A2L text.
pub fn text(
    module: &str,
    comment: &str,
    model: &dyn Model,
    runtime: &[String],
    xcp: &ifdata::XcpIfData,
) -> String {
    build(module, comment, model, runtime, xcp).write_to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_a2l_reads_back_and_holds_every_value_at_its_address() {
        let model = leafhil_model_for_tests();
        let rt = vec!["state".to_string(), "cycle".to_string()];
        let text = text("leafhil", "test", model.as_ref(), &rt, &both_transports());
        let (f, log) = a2lfile::load_from_string(&text, None, true).unwrap();
        assert!(log.is_empty(), "{log:?}");
        assert!(f.check().is_empty(), "{:?}", f.check());
        let m = &f.project.module[0];
        let n_ports = model.inputs().len() + model.outputs().len();
        assert_eq!(m.measurement.len(), n_ports + rt.len());
        let fz = m.measurement.get("out.z.fz_n").unwrap();
        let k = model.output_index("z.fz_n").unwrap();
        assert_eq!(
            fz.ecu_address.as_ref().unwrap().address,
            Region::Outputs.address(k).unwrap()
        );
        let t = model.tunables();
        assert_eq!(m.characteristic.len(), t.len());
        let c = m.characteristic.get(&format!("par.{}", t[0].name)).unwrap();
        assert_eq!(c.address, Region::Tunables.address(0).unwrap());
        assert_eq!((c.lower_limit, c.upper_limit), (t[0].min, t[0].max));
    }

    fn both_transports() -> ifdata::XcpIfData {
        ifdata::XcpIfData {
            events: crate::xcp::daq::loop_events(1_000_000),
            udp: Some(ifdata::UdpIf {
                host: ifdata::UdpHost::Ip(std::net::Ipv4Addr::LOCALHOST.into()),
                port: 5555,
            }),
            can: Some(ifdata::CanIf {
                master_id: 0x8000_0700,
                slave_id: 0x701,
                broadcast_id: Some(0x7FF),
                bitrate: Some(500_000),
                fd: true,
                data_bitrate: Some(2_000_000),
                max_dlc: 64,
                pad: false,
            }),
        }
    }

    fn leafhil_model_for_tests() -> Box<dyn Model> {
        crate::config::load(std::path::Path::new("../../config/rig_spring.toml"))
            .unwrap()
            .into_model()
    }
}
