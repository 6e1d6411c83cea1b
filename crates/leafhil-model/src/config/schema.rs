//! The config file schema: every key, its unit and its default. Unknown keys are errors.

use serde::Deserialize;

use crate::AxisMode;

/// Top level of a model config file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Which model the file describes: `"spring"` (one leaf spring on the leaf-spring test rig),
    /// `"bogie"` (tandem equalizer) or `"assembly"` (named parts stepped together). Required.
    pub kind: ModelKind,
    /// Fixed model step \[µs\]: the loop's cycle, 100 (10 kHz) … 1 000 000 (1 Hz). Default
    /// 1000 (1 kHz). The DBC's messages keep their own periods whatever the rate (sent every
    /// so many cycles; received values held between frames).
    pub step_us: Option<u32>,
    /// The loop rate \[Hz\], 1 … 10 000, instead of `step_us`: its period must be a whole number
    /// of microseconds. Default: from `step_us`.
    pub rate_hz: Option<u32>,
    /// The leaf spring (kind = "spring").
    pub spring: Option<SpringConfig>,
    /// The test rig around the spring (kind = "spring"). Default: see [`RigConfig`].
    pub rig: Option<RigConfig>,
    /// UMTRI leaf friction on the vertical axis (kind = "spring"). Default: none.
    pub friction: Option<FrictionConfig>,
    /// Vertical damper (kind = "spring"). Default: none.
    pub damper: Option<DamperConfig>,
    /// Settings of `leafhil bench`.
    #[serde(default)]
    pub bench: BenchConfig,
    /// The tandem equalizer bogie (kind = "bogie").
    pub bogie: Option<BogieConfig>,
    /// The parts of an assembly (kind = "assembly"), stepped in this order. Required there.
    pub part: Option<Vec<PartConfig>>,
    /// Delay compensation for a closed loop through a rig (any kind). Default: none.
    pub compensation: Option<CompensationConfig>,
}

/// Delay compensation: the displacement inputs predicted over the loop's delay by polynomial
/// extrapolation (see `leafhil_model::compensate`). A model config or the HIL config holds
/// it (the HIL config's is written into the record's model text, so a record verifies alone).
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct CompensationConfig {
    /// The input ports to predict. Default: every displacement input (unit `mm` or `mrad`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ports: Option<Vec<String>>,
    /// The extrapolation's order, 1 (linear) … 3 (cubic). Default 2.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub order: Option<u32>,
    /// The delay to predict over \[ms\], 0 … 50: the rig's measured round trip. Required.
    pub delay_ms: f64,
    /// The largest prediction, in each port's unit (mm, mrad), > 0. Default 5.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_lead: Option<f64>,
    /// `[compensation.adapt]`: estimate the delay while the test runs from the force the rig
    /// measured; `delay_ms` is then the fallback. Default: none (the configured delay).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adapt: Option<AdaptConfig>,
}

/// `[compensation.adapt]` (see `leafhil_model::compensate::AdaptDef`).
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptConfig {
    /// The output whose measured value the rig sends back, as the input `measured.<port>`.
    /// Default `z.fz_n`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub measured: Option<String>,
    /// The estimate's memory \[s\], 0.05 … 60. Default 0.5.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub window_s: Option<f64>,
    /// The measurement's own lag \[ms\], 0 … 50. Default 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cell_lag_ms: Option<f64>,
    /// The share of the measured force's variance the delayed force must explain, 0.5 … 1.
    /// Default 0.9.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_fit: Option<f64>,
    /// The largest delay the estimate may give \[ms\], > 0 and ≤ 50. Default 20.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_delay_ms: Option<f64>,
    /// The least standard deviation of the measured force (its unit), ≥ 0. Default 100.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_std: Option<f64>,
    /// How long the last trusted estimate is held while none can be trusted \[s\], 0 … 60.
    /// Default 1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hold_s: Option<f64>,
}

/// One part of an assembly: a spring or bogie model config, its ports under `name`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartConfig {
    /// Prefix of the part's ports (`front.left` → `front.left.z.fz_n`): letters, digits,
    /// `_`, and `.` between words. Required.
    pub name: String,
    /// The part's model config file, relative to this file. One of `config` and `text`.
    pub config: Option<std::path::PathBuf>,
    /// The part's model config itself, as TOML text (what a record stores, so that it
    /// verifies without the files it was made from). One of `config` and `text`.
    pub text: Option<String>,
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
/// Which model a config file describes.
pub enum ModelKind {
    /// One leaf spring on the leaf-spring test rig.
    Spring,
    /// A tandem equalizer (two axles on an equalizer leaf spring per side).
    Bogie,
    /// Named springs and bogies stepped together.
    Assembly,
}

/// One leaf spring: material, clamp, discretisation and its two halves.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpringConfig {
    /// Vertical seat load at the design (flat) position, F_N \[N\]. Default 0.
    #[serde(default)]
    pub design_load_n: f64,
    /// Total length of the rigid U-bolt seat (centre clamp) \[mm\]; half of it is rigid on each
    /// side of the seat centre. Default 150.
    #[serde(default = "default_clamp")]
    pub clamp_length_mm: f64,
    /// Young's modulus E \[MPa\]. Default 206000 (spring steel).
    #[serde(default = "default_e")]
    pub youngs_modulus_mpa: f64,
    /// Shear modulus G \[MPa\]. Default 79300.
    #[serde(default = "default_g")]
    pub shear_modulus_mpa: f64,
    /// Beam elements per half, 1..=10 (seed 001). Nodes are placed at leaf ends and the
    /// S-bump first, then by halving the longest element. Default 8.
    #[serde(default = "default_elements")]
    pub elements: usize,
    /// Front half (towards +x, the fixed eye on most trucks). Required.
    pub front: HalfConfig,
    /// Rear half. Required.
    pub rear: HalfConfig,
    /// Stiffness-based parameterization instead of per-half geometry. Default: none.
    pub stiffness: Option<StiffnessConfig>,
    /// How the leaves share the load: `"tied"` (each leaf its own beam on its own axis, tied
    /// to its neighbours where they touch, free to slide along them) or `"summed"` (seed 001's
    /// one beam, the leaves' stiffnesses added). Default `"tied"`; a record made before the
    /// tied stack (format 3) is rebuilt as `"summed"`.
    pub stack: Option<StackKind>,
    /// Length of the liner at a tapered lower leaf's tip, along the leaf \[mm\] (a tied stack
    /// of parabolic leaves touches only there). Default 40.
    #[serde(default = "default_tip_liner")]
    pub tip_liner_mm: f64,
    /// Each leaf's peak bending stress as an output port (`front.leaf1.stress_mpa`, … in
    /// MPa), for the record, the console, XCP and the FMU. Default `true`; a record of format
    /// 3 is rebuilt without them.
    pub leaf_stress_outputs: Option<bool>,
}

/// How the leaves of a stack share the load; see [`SpringConfig::stack`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StackKind {
    /// Each leaf its own beam, tied to its neighbours (the default: [`super::Defaults`]).
    Tied,
    /// One beam, the leaves' stiffnesses summed (seed 001).
    Summed,
}

fn default_tip_liner() -> f64 {
    crate::stack::DEFAULT_LINER * 1e3
}

fn default_clamp() -> f64 {
    150.0
}
fn default_e() -> f64 {
    206_000.0
}
fn default_g() -> f64 {
    79_300.0
}
fn default_elements() -> usize {
    8
}

/// One half of the spring, seat centre to eye.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HalfConfig {
    /// Seat centre to eye centre \[mm\]. Required.
    pub length_mm: f64,
    /// How the eye is held: `"fixed"` or `"shackle"`. Default `"fixed"`.
    #[serde(default)]
    pub end: EndConfig,
    /// Shackle link length, pin to pin \[mm\]. Required for a shackle end.
    pub shackle_length_mm: Option<f64>,
    /// `"hanging"` (frame bracket above the eye: link in compression, the usual truck rear
    /// shackle) or `"standing"` (link in tension). Default `"hanging"`.
    #[serde(default)]
    pub shackle: ShackleKind,
    /// Eye centre above the beam axis \[mm\]; negative for a down-turned eye. Default 0.
    #[serde(default)]
    pub eye_radius_mm: f64,
    /// Radial (x, z) stiffness of the eye bushing in series with the leaf [N/mm].
    /// Default: none (rigid).
    pub eye_radial_stiffness_n_per_mm: Option<f64>,
    /// Axial (y) stiffness of the eye bushing [N/mm]. Required with the radial one.
    pub eye_axial_stiffness_n_per_mm: Option<f64>,
    /// The bushing's conical rate about the leaf's x axis: what resists the leaf twisting at
    /// the eye under roll [N·m/rad]. Only with a bushing. Default 15000 (≈ 260 N·m/deg, a
    /// rubber truck eye bushing; give the datasheet's figure). Without a bushing the twist is
    /// rigid (seed 001).
    pub eye_twist_stiffness_nm_per_rad: Option<f64>,
    /// The bushing's conical rate about the vertical axis: what resists the eye yawing on its
    /// pin under lateral load [N·m/rad]. Only with a bushing. Default 15000. Without a bushing
    /// the yaw is free (seed 001).
    pub eye_yaw_stiffness_nm_per_rad: Option<f64>,
    /// Leaf width for `leaves` \[mm\].
    pub width_mm: Option<f64>,
    /// Geometry: a leaf stack, main leaf first. Exclusive with `profile`.
    pub leaves: Option<Vec<LeafConfig>>,
    /// Geometry: width and thickness tables along the half. Exclusive with `leaves`.
    pub profile: Option<ProfileConfig>,
    /// S-bump (wind-up stop on the seat) acting on this half. Default: none.
    pub s_bump: Option<SBumpConfig>,
}

#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
/// How a spring's eye is held to the frame.
pub enum EndConfig {
    #[default]
    /// Pinned to the frame: the shortening becomes an axial force. Default.
    Fixed,
    /// On a swinging shackle link: the eye moves with the shortening.
    Shackle,
}

#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
/// Which way a shackle link stands.
pub enum ShackleKind {
    #[default]
    /// Frame bracket above the eye: the link is in compression under load. Default.
    Hanging,
    /// Frame bracket below the eye: the link is in tension.
    Standing,
}

/// One leaf of a stack.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeafConfig {
    /// Leaf thickness \[mm\]. Required.
    pub thickness_mm: f64,
    /// Reach of the leaf from the seat centre in this half \[mm\]; the main leaf reaches the
    /// eye. Required.
    pub length_mm: f64,
    /// Width of this leaf \[mm\]. Default: the half's `width_mm`.
    pub width_mm: Option<f64>,
    /// The leaf wraps the main leaf's eye (a wrapper, "Berlin" or military wrap) and so
    /// carries the eye's axial force with it. Leaves that reach the eye always do; the
    /// others only bend. Default false.
    #[serde(default)]
    pub wraps_eye: bool,
}

/// Width and thickness along the half, interpolated linearly.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileConfig {
    /// Positions from the seat centre \[mm\], strictly increasing. Required.
    pub x_mm: Vec<f64>,
    /// Width at each position \[mm\]. Required.
    pub width_mm: Vec<f64>,
    /// Thickness at each position \[mm\]. Required.
    pub thickness_mm: Vec<f64>,
    /// Number of identical leaves with this profile, 1…50. Default 1.
    #[serde(default = "one")]
    pub count: usize,
    /// How many of them carry the eye's axial force: 1 (the main leaf forms the eye) or 2
    /// (a second leaf wraps it), 1…count. Default 1.
    #[serde(default = "one")]
    pub eye_leaves: usize,
}

fn one() -> usize {
    1
}

/// The S-bump: a gap at a node; constant contact stiffness or a force table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SBumpConfig {
    /// Position from the seat centre \[mm\]; a node is placed here. Required.
    pub x_mm: f64,
    /// Free gap at the design position \[mm\]. Required.
    pub gap_mm: f64,
    /// `"up"` (stop above the leaf) or `"down"`. Default `"up"`.
    #[serde(default)]
    pub direction: BumpDirection,
    /// Constant contact stiffness [N/mm]. Exclusive with `force_table`.
    pub stiffness_n_per_mm: Option<f64>,
    /// Contact force against penetration, from (0, 0), never decreasing.
    pub force_table: Option<PenetrationTable>,
}

#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
/// Which side of the leaf an S-bump is on.
pub enum BumpDirection {
    #[default]
    /// Above the leaf: it touches as the spring deflects up. Default.
    Up,
    /// Below the leaf.
    Down,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
/// An S-bump contact law as a table of force over penetration.
pub struct PenetrationTable {
    /// Penetration \[mm\].
    pub penetration_mm: Vec<f64>,
    /// Contact force \[N\].
    pub force_n: Vec<f64>,
}

/// Stiffness-based parameterization (seed 001, Fig. 2): parabolic leaves from a rate.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StiffnessConfig {
    /// Required vertical rate at the seat, C_z0 [N/mm]. Required.
    pub vertical_rate_n_per_mm: f64,
    /// Leaf width b \[mm\]. Required.
    pub width_mm: f64,
    /// Maximum bending stress at the design load, σ_B \[MPa\]. Required.
    pub sigma_b_mpa: f64,
    /// Number of identical parabolic leaves, 1…50. Default 1.
    #[serde(default = "one")]
    pub leaf_count: usize,
    /// How many of them carry the eye's axial force (as `profile.eye_leaves`), 1…leaf_count.
    /// Default 1.
    #[serde(default = "one")]
    pub eye_leaves: usize,
    /// h_max / h_min (clamp edge to eye). Default 3.
    #[serde(default = "default_ratio")]
    pub thickness_ratio: f64,
    /// Relative tolerance on C_z0. Default 0.005.
    #[serde(default = "default_tol")]
    pub tolerance: f64,
}

fn default_ratio() -> f64 {
    3.0
}
fn default_tol() -> f64 {
    0.005
}

/// The leaf-spring test rig.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    /// Distance of the brake force line below the seat (brake lever) \[mm\]. Default 500.
    #[serde(default = "default_brake_lever")]
    pub brake_lever_mm: f64,
    /// Control mode of each axis before the rig commands one.
    #[serde(default)]
    pub modes: RigModes,
}

/// The default brake lever \[mm\]: 500.
pub fn default_brake_lever() -> f64 {
    500.0
}

/// Axis modes: `"displacement"` or `"force"`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigModes {
    /// Brake cylinder. Default `"force"`.
    pub brake: AxisMode,
    /// Lateral. Default `"force"`.
    pub y: AxisMode,
    /// Vertical. Default `"displacement"`.
    pub z: AxisMode,
    /// Roll about x. Default `"displacement"` (held).
    pub roll: AxisMode,
    /// Wind-up about y. Default `"force"` (free).
    pub windup: AxisMode,
    /// Yaw about z. Default `"displacement"` (held).
    pub yaw: AxisMode,
}

/// UMTRI friction (seed 004, eq. 1.1).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrictionConfig {
    /// Constant Coulomb force, the envelope half-width \[N\]. Exclusive with `coulomb`.
    pub coulomb_n: Option<f64>,
    /// Coulomb force against deflection. Exclusive with `coulomb_n`.
    pub coulomb: Option<CoulombTable>,
    /// β_c while loading \[mm\]. Default 1.0 (seed: 1e-3 m).
    #[serde(default = "one_f")]
    pub beta_c_loading_mm: f64,
    /// β_s while loading [-]. Default 1e-3 (seed).
    #[serde(default = "milli")]
    pub beta_s_loading: f64,
    /// β_c while unloading \[mm\]. Default 1.0.
    #[serde(default = "one_f")]
    pub beta_c_unloading_mm: f64,
    /// β_s while unloading [-]. Default 1e-3.
    #[serde(default = "milli")]
    pub beta_s_unloading: f64,
    /// V_limit of the smooth sign [mm/s]. Default 1.0: the seed's ADAMS default (100 mm/s)
    /// would make the loop rate-dependent, against its own finding of frequency independence.
    #[serde(default = "one_f")]
    pub v_limit_mm_per_s: f64,
    /// V_viscous [mm/s]: viscous model below 0.1·V_viscous; ≤ 0 is UMTRI always. Default 0.
    #[serde(default)]
    pub v_viscous_mm_per_s: f64,
}

fn one_f() -> f64 {
    1.0
}
fn milli() -> f64 {
    1e-3
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
/// Coulomb friction force as a table over deflection.
pub struct CoulombTable {
    /// Deflection \[mm\].
    pub deflection_mm: Vec<f64>,
    /// Coulomb force \[N\], ≥ 0.
    pub force_n: Vec<f64>,
}

/// Damper F_DAMP(dh/dt) (seed 000, eq. 5).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DamperConfig {
    /// Deflection rate [mm/s], strictly increasing.
    pub velocity_mm_per_s: Vec<f64>,
    /// Damper force \[N\].
    pub force_n: Vec<f64>,
}

/// `leafhil bench` settings.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BenchConfig {
    /// Vertical travel of the shortening sweep, ± \[mm\], 0 < travel ≤ 500. Default 80.
    pub travel_mm: f64,
    /// Points of the sweep, 2…10 000. Default 17.
    pub sweep_points: usize,
    /// Amplitude of the friction loop \[mm\], 0 < amplitude ≤ 500. Default 20.
    pub amplitude_mm: f64,
    /// Frequency of the friction loop \[Hz\], 0.01…100 (and below half the step rate).
    /// Default 1.
    pub frequency_hz: f64,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            travel_mm: 80.0,
            sweep_points: 17,
            amplitude_mm: 20.0,
            frequency_hz: 1.0,
        }
    }
}

/// Tandem equalizer bogie (seed 000, eq. 7–8).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BogieConfig {
    /// One of the four springs of seed 000 Table 1: `"few_leaf_3"`, `"few_leaf_5"`,
    /// `"multi_leaf_9"`, `"multi_leaf_12"`. Sets the rate and the friction level.
    pub preset: Option<Preset>,
    /// Spring track B1 \[mm\]. Default 1000.
    #[serde(default = "default_track")]
    pub spring_track_mm: f64,
    /// Equalizer spring length l_b, end to end \[mm\]. Default 1400, or the eye-to-eye length
    /// of the `equalizer` spring (giving both, they must agree within 1 mm).
    pub equalizer_length_mm: Option<f64>,
    /// Bench rate at the trunnion seat [N/mm]; C_M = rate·l_b²/16. Overrides the preset.
    pub bench_rate_n_per_mm: Option<f64>,
    /// Angular bending stiffness C_M [N·m/rad]. Overrides the preset.
    pub c_m_nm_per_rad: Option<f64>,
    /// The equalizer leaf as a spring model (geometry- or stiffness-based): C_M then comes
    /// from its tangent vertical rate at its design load, C_M = k·l_b²/16. Exclusive with
    /// `bench_rate_n_per_mm` and `c_m_nm_per_rad`; overrides the preset's rate.
    pub equalizer: Option<EqualizerSpringConfig>,
    /// Trunnion load per side at the design position \[N\]. Default 0, or the `equalizer`
    /// spring's `design_load_n`.
    pub design_load_per_side_n: Option<f64>,
    /// Leaf friction per side; overrides the preset's level.
    pub friction: Option<FrictionConfig>,
    /// Damper per axle end. Default: none.
    pub damper: Option<DamperConfig>,
}

/// Where a bogie's equalizer spring config is: a file or the text itself (as a record
/// stores it).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EqualizerSpringConfig {
    /// A `kind = "spring"` config file, relative to this file. One of `config` and `text`.
    pub config: Option<std::path::PathBuf>,
    /// The spring config itself, as TOML text. One of `config` and `text`.
    pub text: Option<String>,
}

fn default_track() -> f64 {
    1000.0
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
/// The four springs of seed 000 Table 1.
pub enum Preset {
    #[serde(rename = "few_leaf_3")]
    /// Few-leaf spring, 3 leaves.
    FewLeaf3,
    #[serde(rename = "few_leaf_5")]
    /// Few-leaf spring, 5 leaves.
    FewLeaf5,
    #[serde(rename = "multi_leaf_9")]
    /// Multi-leaf spring, 9 leaves.
    MultiLeaf9,
    #[serde(rename = "multi_leaf_12")]
    /// Multi-leaf spring, 12 leaves.
    MultiLeaf12,
}

impl Default for RigConfig {
    fn default() -> Self {
        Self {
            brake_lever_mm: default_brake_lever(),
            modes: RigModes::default(),
        }
    }
}

impl Default for RigModes {
    fn default() -> Self {
        Self {
            brake: AxisMode::Force,
            y: AxisMode::Force,
            z: AxisMode::Displacement,
            roll: AxisMode::Displacement,
            windup: AxisMode::Force,
            yaw: AxisMode::Displacement,
        }
    }
}
