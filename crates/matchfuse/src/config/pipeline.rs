//! The pipeline config (`configs/*.yaml`): one section per stage, every field
//! documented with its default. Scenes pick a pipeline file and override
//! fields under `overrides:`. Later stages add their sections here.

use super::validate::Checker;
use serde::{Deserialize, Serialize};

/// The built-in pipeline config, used when a scene names none.
pub const DEFAULT_PIPELINE_YAML: &str = include_str!("../../../../configs/default.yaml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
#[derive(Default)]
pub struct PipelineConfig {
    pub ingest: IngestConfig,
    pub fragment: FragmentConfig,
    pub tsdf: TsdfConfig,
    pub tracking: TrackingConfig,
    pub features: FeaturesConfig,
    pub colour: ColourConfig,
    pub matching: MatchingConfig,
    pub ba: BaConfig,
    pub refine: RefineConfig,
    pub global: GlobalConfig,
    pub export: ExportConfig,
}

/// A format other tools read (`export.formats`, `matchfuse export --format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum ExportFormat {
    /// The COLMAP text model.
    Colmap,
    /// nerfstudio's `transforms.json`.
    Nerfstudio,
    /// Open3D pose graphs.
    Open3d,
}

impl ExportFormat {
    pub fn name(self) -> &'static str {
        match self {
            ExportFormat::Colmap => "colmap",
            ExportFormat::Nerfstudio => "nerfstudio",
            ExportFormat::Open3d => "open3d",
        }
    }
}

/// What `run` exports at its end, into `<result>/export/FORMAT/`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ExportConfig {
    /// Formats written after the run (empty: none; `matchfuse export` writes them on demand).
    pub formats: Vec<ExportFormat>,
}

/// A local descriptor method (`features.descriptor`; `--descriptor` and
/// `--methods` on the command line). Its names and methods are in `descriptor`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Method {
    #[serde(rename = "3dmatch")]
    #[cfg_attr(feature = "clap", value(name = "3dmatch"))]
    ThreeDMatch,
    Fpfh,
    Spin,
}

/// Geometric keypoints and descriptors on each fragment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FeaturesConfig {
    /// `3dmatch`, `fpfh` or `spin`.
    pub descriptor: Method,
    /// Keypoints per fragment (the paper: 5000).
    pub keypoints: usize,
    /// A `.mfnet` weights file (relative to the pipeline file's folder); empty = the shipped model.
    pub weights: String,
    /// Seed of the keypoint sampling.
    pub seed: u64,
    /// Crop every fragment's patches in one orientation (the first fragment's camera axes, through the odometry) instead of each fragment's own camera axes.
    pub common_orientation: bool,
}

impl Default for FeaturesConfig {
    fn default() -> Self {
        FeaturesConfig {
            descriptor: Method::ThreeDMatch,
            keypoints: 5000,
            weights: String::new(),
            seed: 1,
            common_orientation: true,
        }
    }
}

/// SIFT-style colour features on keyframes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ColourConfig {
    /// Every k-th frame of a fragment is a keyframe (its first frame always).
    pub keyframe_every: usize,
    /// Keypoints per keyframe at most, strongest first.
    pub max_features: usize,
    /// DoG contrast threshold (OpenCV's 0.04).
    pub contrast_threshold: f64,
    /// Principal-curvature ratio limit.
    pub edge_threshold: f64,
    /// Double the image first.
    pub upsample: bool,
    /// Lowe's ratio test.
    pub ratio: f64,
    /// A keypoint whose 3×3 depth neighbourhood spans more than this fraction of its depth is on a depth edge and dropped.
    pub depth_edge_fraction: f64,
}

impl Default for ColourConfig {
    fn default() -> Self {
        ColourConfig {
            keyframe_every: 10,
            max_features: 1500,
            contrast_threshold: 0.04,
            edge_threshold: 10.0,
            upsample: false,
            ratio: 0.8,
            depth_edge_fraction: 0.03,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum MatchingMode {
    /// 3DMatch (or the configured descriptor) matches only.
    Geometry,
    /// SIFT matches only.
    #[cfg_attr(feature = "clap", value(alias = "color"))]
    Colour,
    /// Both, merged.
    Both,
}

impl MatchingMode {
    pub fn name(self) -> &'static str {
        match self {
            MatchingMode::Geometry => "geometry",
            MatchingMode::Colour => "colour",
            MatchingMode::Both => "both",
        }
    }
    pub fn geometry(self) -> bool {
        self != MatchingMode::Colour
    }
    pub fn colour(self) -> bool {
        self != MatchingMode::Geometry
    }
}

/// Fragment-pair matching and verification.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MatchingConfig {
    /// `geometry`, `colour` or `both`.
    pub mode: MatchingMode,
    /// Pairs registered per fragment, best by descriptor-space retrieval (consecutive fragments always).
    pub candidates_per_fragment: usize,
    /// Descriptors per fragment used by the retrieval score.
    pub retrieval_descriptors: usize,
    /// Partners per fragment the retrieval score is computed for, the most
    /// similar by bag of words (all others when there are fewer): keeps
    /// retrieval linear in the fragments.
    pub retrieval_shortlist: usize,
    /// RANSAC inliers a modality needs to verify a pair.
    pub min_inliers: usize,
    /// ... and this fraction of its matches.
    pub min_inlier_ratio: f64,
    /// Overlap a verified pair needs: the larger of either fragment's fraction of points within 3 cm
    /// of the other after alignment (the verifier's rule, which also checks free space).
    pub min_overlap: f64,
    /// RANSAC inlier threshold for geometric matches (3DMatch: 0.05 m).
    pub geometry_threshold_m: f64,
    /// RANSAC inlier threshold for colour matches.
    pub colour_threshold_m: f64,
    /// Models of the two modalities agree within this rotation (degrees) ...
    pub agree_deg: f64,
    /// ... and translation (metres).
    pub agree_m: f64,
    /// RANSAC seed.
    pub seed: u64,
}

impl Default for MatchingConfig {
    fn default() -> Self {
        MatchingConfig {
            mode: MatchingMode::Both,
            candidates_per_fragment: 8,
            retrieval_descriptors: 256,
            retrieval_shortlist: 24,
            min_inliers: 15,
            min_inlier_ratio: 0.0,
            min_overlap: 0.2,
            geometry_threshold_m: 0.05,
            colour_threshold_m: 0.03,
            agree_deg: 5.0,
            agree_m: 0.1,
            seed: 1,
        }
    }
}

/// Robust kernels of bundle adjustment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobustKernel {
    /// ρ(s) = s.
    Squared,
    /// ρ(s) = s for s ≤ δ², 2δ√s − δ² beyond.
    Huber,
    /// ρ(s) = δ² ln(1 + s/δ²).
    Cauchy,
    /// ρ(s) = δ² s / (δ² + s) (redescending).
    GemanMcclure,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BaInit {
    /// Rotation synchronisation and translation averaging (clarabel LPs).
    Global,
    /// The odometry chain of the fragment stage.
    Odometry,
}

/// Bundle adjustment of fragment poses and landmarks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaConfig {
    /// `global` or `odometry`.
    pub init: BaInit,
    /// `squared`, `huber`, `cauchy` or `geman_mcclure`.
    pub kernel: RobustKernel,
    /// Kernel scale in whitened units (σ).
    pub kernel_scale: f64,
    /// Levenberg–Marquardt iterations at most.
    pub max_iterations: usize,
    /// A pair edge whose median correspondence residual after BA exceeds this is rejected (metres; the worst one per round).
    pub reject_edge_m: f64,
    /// Rounds of edge rejection at most.
    pub max_rejections: usize,
    /// Use the tracking link between consecutive fragments as constraints.
    pub odometry: bool,
    /// σ of the odometry link's virtual correspondences (metres): about the drift of tracking
    /// over a fragment; much larger and the pair edges' coarser correspondences outweigh the odometry
    /// (docs/reconstruction.md).
    pub odometry_sigma_m: f64,
    /// Virtual correspondences per odometry link.
    pub odometry_points: usize,
    /// Weight of an odometry link against a pair edge (weight 1) in the global initialisation's L1 averaging.
    pub odometry_init_weight: f64,
    /// Before BA, optimise the pose graph of odometry links and pair edges with a line process (Choi et al. 2015)
    /// and switch off the pair edges no cycle supports.
    pub line_process: bool,
    /// RMS displacement of a pair edge's points (metres) at which its line-process weight falls to the prune
    /// threshold 1/4, at least; the scale used is three times the pair edges' median residual, between this
    /// and five times this.
    pub line_process_scale_m: f64,
    /// Before the pose graph, warp the raw depth frames of each verified pair into each other and leave out
    /// the pairs the depth contradicts (`stages::depth_check`).
    pub depth_check: bool,
}

impl Default for BaConfig {
    fn default() -> Self {
        BaConfig {
            init: BaInit::Global,
            kernel: RobustKernel::Cauchy,
            kernel_scale: 3.0,
            max_iterations: 50,
            reject_edge_m: 0.05,
            max_rejections: 50,
            odometry: true,
            odometry_sigma_m: 0.005,
            odometry_points: 20,
            odometry_init_weight: 2.0,
            line_process: true,
            line_process_scale_m: 0.05,
            depth_check: true,
        }
    }
}

/// Frame-level refinement after bundle adjustment: every frame re-aligned
/// to the global TSDF of all frames at their adjusted poses (frame-to-model
/// ICP with the tracking settings, starting at the adjusted pose). BA moves
/// fragments rigidly; this lets the frames inside a fragment follow the
/// surfaces the other fragments saw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RefineConfig {
    /// Rounds of fusing and re-aligning; 0 = off (a second round moves frames
    /// little; docs/reconstruction.md).
    pub rounds: usize,
    /// ICP iterations per pyramid level, finest first; 0 leaves a level out; the default uses half and
    /// quarter resolution (the start is within a few centimetres, and the global model's voxels are 1 cm).
    pub iterations: Vec<usize>,
    /// Voxel edge of the model frames are aligned to (metres).
    pub voxel_size_m: f64,
    /// Its truncation (metres).
    pub truncation_m: f64,
    /// A frame keeps its adjusted pose when re-alignment would move it farther (metres).
    pub max_move_m: f64,
    /// ... or turn it more (degrees).
    pub max_turn_deg: f64,
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig {
            rounds: 1,
            iterations: vec![0, 4, 4],
            voxel_size_m: 0.006,
            truncation_m: 0.03,
            max_move_m: 0.1,
            max_turn_deg: 5.0,
        }
    }
}

/// The global TSDF of every frame at its optimised pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GlobalConfig {
    /// Voxel edge (metres).
    pub voxel_size_m: f64,
    /// Truncation (metres).
    pub truncation_m: f64,
    /// Integrate every k-th frame.
    pub frame_step: usize,
    /// Chunks of space the volume is fused in (`tsdf::chunks`); 0: one
    /// volume when it fits in memory (`tsdf.memory_budget_mb`, the
    /// machine's or the job's limit), else as many as keep each within half.
    pub chunks: usize,
}

impl Default for GlobalConfig {
    fn default() -> Self {
        GlobalConfig { voxel_size_m: 0.01, truncation_m: 0.04, frame_step: 1, chunks: 0 }
    }
}

/// Frame-to-model tracking inside fragments (KinectFusion-style
/// point-to-plane ICP against the TSDF raycast, coarse to fine).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingConfig {
    /// Gauss-Newton iterations per pyramid level, finest first; its length is the number of levels. The coarsest level needs the most iterations: it has to cover a fast turn.
    pub iterations: Vec<usize>,
    /// Correspondences farther apart are rejected (metres, finest level; doubled per coarser level).
    pub max_distance_m: f64,
    /// Correspondences whose normals differ more are rejected (degrees).
    pub max_normal_angle_deg: f64,
    /// A frame fails when fewer of its valid pixels find a correspondence.
    pub min_inlier_fraction: f64,
    /// A frame fails when it moves farther than this from the previous one (metres).
    pub max_step_m: f64,
    /// ... or turns more than this (degrees).
    pub max_step_deg: f64,
    /// Weight of the photometric residual (intensity in [0, 1] against metres); 0 = geometry only.
    /// Without it ICP slides along walls with little relief; much weaker and it loses the rooms whose only
    /// intensity edges are object outlines (measurements in docs/fusion-and-tracking.md).
    pub photometric_weight: f64,
    /// Coarsest pyramid level (0 = finest) that uses the photometric term. The default, 2, uses all three
    /// levels; close-range captures with auto-exposure do better with 1.
    pub photometric_from_level: usize,
    /// 0: the photometric term acts in every direction of the pose. Otherwise only in the directions the
    /// geometry constrains weakly: eigenvectors of the point-to-plane normal matrix whose eigenvalue is below
    /// this fraction of the largest, so real colour (auto-exposure, rolling shutter, JPEG) cannot pull the
    /// directions the depth already fixes, while plain walls and textureless rooms keep the colour where
    /// geometry alone slides (docs/fusion-and-tracking.md).
    pub photometric_subspace_ratio: f64,
    /// With `photometric_subspace_ratio` > 0: the photometric residuals' weight in the other directions, those
    /// the geometry constrains, as a share of `photometric_weight` (0 = none there, 1 = full). About the
    /// ratio of the two residuals' noise on real sensors (a few mm of depth against a few hundredths of the
    /// intensity range), so colour refines what depth fixes without outweighing it (docs/fusion-and-tracking.md).
    pub photometric_constrained_weight: f64,
    /// Per iteration, the colour may take a larger share than `photometric_constrained_weight` in the directions
    /// the geometry constrains (up to the full weight) only while its step raises the geometric cost by at most
    /// this fraction over the geometry-only step: colour that agrees with the depth (clean or well-registered
    /// colour) keeps its full weight, colour that pulls against it (real exposure, misregistration, rolling
    /// shutter) drops to the constrained share (docs/fusion-and-tracking.md); 0 = always the
    /// constrained share.
    pub photometric_max_cost_increase: f64,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        TrackingConfig {
            iterations: vec![6, 10, 20],
            max_distance_m: 0.05,
            max_normal_angle_deg: 30.0,
            min_inlier_fraction: 0.25,
            max_step_m: 0.2,
            max_step_deg: 20.0,
            photometric_weight: 1.0,
            photometric_from_level: 2,
            photometric_subspace_ratio: 0.05,
            photometric_constrained_weight: 0.1,
            photometric_max_cost_increase: 0.05,
        }
    }
}

/// Depth ingestion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IngestConfig {
    /// Depth below this is treated as invalid (metres).
    pub depth_min_m: f64,
    /// Depth above this is treated as invalid (metres; 3DMatch drops > 6 m).
    pub depth_max_m: f64,
    /// `auto`: estimate from the frames whether colour is registered to depth and resample it onto the depth pixels when it is not (7-Scenes' raw Kinect colour); `off`: take colour as registered.
    pub colour_registration: ColourRegistrationMode,
}

/// `ingest.colour_registration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ColourRegistrationMode {
    Auto,
    Off,
}

impl Default for IngestConfig {
    fn default() -> Self {
        IngestConfig { depth_min_m: 0.3, depth_max_m: 6.0, colour_registration: ColourRegistrationMode::Auto }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FragmentPoses {
    /// Track the camera inside each fragment (frame-to-model ICP).
    Track,
    /// Use the dataset's poses, as 3DMatch built its benchmark.
    Given,
}

/// Fragment construction (3DMatch: 50 frames per fragment).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FragmentConfig {
    /// Frames fused into one fragment.
    pub frames: usize,
    /// Frames shared by consecutive fragments.
    pub overlap: usize,
    /// `track` or `given`.
    pub poses: FragmentPoses,
}

impl Default for FragmentConfig {
    fn default() -> Self {
        FragmentConfig { frames: 50, overlap: 0, poses: FragmentPoses::Track }
    }
}

/// TSDF volume (3DMatch fragments: 6 mm voxels, 3 cm truncation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TsdfConfig {
    /// Voxel edge in metres.
    pub voxel_size_m: f64,
    /// Truncation distance in metres; must exceed the voxel size.
    pub truncation_m: f64,
    /// Cap on the running-average weight.
    pub max_weight: f64,
    /// Memory the volume may use before the stage stops with an error (MiB).
    pub memory_budget_mb: usize,
}

impl Default for TsdfConfig {
    fn default() -> Self {
        TsdfConfig { voxel_size_m: 0.006, truncation_m: 0.03, max_weight: 128.0, memory_budget_mb: 4096 }
    }
}

impl PipelineConfig {
    pub fn check(&self, c: &mut Checker) {
        c.section("ingest", |c| {
            let i = &self.ingest;
            c.positive("depth_min_m", i.depth_min_m);
            c.positive("depth_max_m", i.depth_max_m);
            c.below("depth_min_m", i.depth_min_m, "depth_max_m", i.depth_max_m);
        });
        c.section("fragment", |c| {
            let f = &self.fragment;
            c.in_range("frames", f.frames, 2, 100_000);
            c.rule(f.overlap < f.frames, "overlap", f.overlap, format!("must be < fragment.frames ({})", f.frames));
        });
        c.section("tsdf", |c| {
            let t = &self.tsdf;
            c.positive("voxel_size_m", t.voxel_size_m);
            c.positive("truncation_m", t.truncation_m);
            c.above("truncation_m", t.truncation_m, "voxel_size_m", t.voxel_size_m);
            c.at_least("max_weight", t.max_weight, 1.0);
            c.in_range("memory_budget_mb", t.memory_budget_mb, 16, 1 << 30);
        });
        c.section("features", |c| {
            let f = &self.features;
            // A keypoint costs ~2 KiB of descriptor and patch memory: 10⁶ is ~2 GiB per fragment.
            c.in_range("keypoints", f.keypoints, 50, 1_000_000);
        });
        c.section("colour", |c| {
            let k = &self.colour;
            c.at_least("keyframe_every", k.keyframe_every, 1);
            c.in_range("max_features", k.max_features, 10, 1_000_000);
            c.positive("contrast_threshold", k.contrast_threshold);
            c.at_least("edge_threshold", k.edge_threshold, 1.0);
            c.rule(k.ratio > 0.0 && k.ratio <= 1.0, "ratio", k.ratio, "must be in (0, 1]");
            c.positive("depth_edge_fraction", k.depth_edge_fraction);
        });
        c.section("matching", |c| {
            let m = &self.matching;
            c.in_range("candidates_per_fragment", m.candidates_per_fragment, 1, 10_000);
            c.in_range("retrieval_descriptors", m.retrieval_descriptors, 16, 1_000_000);
            c.in_range("retrieval_shortlist", m.retrieval_shortlist, 1, 100_000);
            c.rule(
                m.retrieval_shortlist >= m.candidates_per_fragment,
                "retrieval_shortlist",
                m.retrieval_shortlist,
                format!("must be >= matching.candidates_per_fragment ({})", m.candidates_per_fragment),
            );
            c.at_least("min_inliers", m.min_inliers, 3);
            c.in_range("min_inlier_ratio", m.min_inlier_ratio, 0.0, 1.0);
            c.in_range("min_overlap", m.min_overlap, 0.0, 1.0);
            c.positive("geometry_threshold_m", m.geometry_threshold_m);
            c.positive("colour_threshold_m", m.colour_threshold_m);
            c.positive("agree_deg", m.agree_deg);
            c.positive("agree_m", m.agree_m);
        });
        c.section("ba", |c| {
            let b = &self.ba;
            c.positive("kernel_scale", b.kernel_scale);
            c.in_range("max_iterations", b.max_iterations, 1, 100_000);
            c.positive("reject_edge_m", b.reject_edge_m);
            c.positive("odometry_sigma_m", b.odometry_sigma_m);
            c.in_range("odometry_points", b.odometry_points, 3, 1_000_000);
            c.positive("odometry_init_weight", b.odometry_init_weight);
            c.positive("line_process_scale_m", b.line_process_scale_m);
        });
        c.section("refine", |c| {
            let r = &self.refine;
            c.in_range("rounds", r.rounds, 0, 10);
            pyramid_levels(c, &r.iterations);
            c.rule(
                r.iterations.iter().all(|&n| n <= 100) && r.iterations.iter().any(|&n| n > 0),
                "iterations",
                format!("{:?}", r.iterations),
                "each level takes 0 to 100 iterations, and at least one level some",
            );
            c.positive("voxel_size_m", r.voxel_size_m);
            c.above("truncation_m", r.truncation_m, "voxel_size_m", r.voxel_size_m);
            c.positive("max_move_m", r.max_move_m);
            c.positive("max_turn_deg", r.max_turn_deg);
        });
        c.section("global", |c| {
            let g = &self.global;
            c.positive("voxel_size_m", g.voxel_size_m);
            c.above("truncation_m", g.truncation_m, "voxel_size_m", g.voxel_size_m);
            c.at_least("frame_step", g.frame_step, 1);
            c.in_range("chunks", g.chunks, 0, 4096);
        });
        c.section("tracking", |c| {
            let t = &self.tracking;
            pyramid_levels(c, &t.iterations);
            c.rule(
                t.iterations.iter().all(|&n| (1..=100).contains(&n)),
                "iterations",
                format!("{:?}", t.iterations),
                "each level needs 1 to 100 iterations",
            );
            c.positive("max_distance_m", t.max_distance_m);
            c.rule(
                t.max_normal_angle_deg > 0.0 && t.max_normal_angle_deg <= 90.0,
                "max_normal_angle_deg",
                t.max_normal_angle_deg,
                "must be in (0, 90]",
            );
            c.rule(
                t.min_inlier_fraction > 0.0 && t.min_inlier_fraction < 1.0,
                "min_inlier_fraction",
                t.min_inlier_fraction,
                "must be in (0, 1)",
            );
            c.positive("max_step_m", t.max_step_m);
            c.positive("max_step_deg", t.max_step_deg);
            c.rule(
                t.photometric_weight >= 0.0 && t.photometric_weight.is_finite(),
                "photometric_weight",
                t.photometric_weight,
                "must be >= 0",
            );
            c.rule(
                (0.0..1.0).contains(&t.photometric_subspace_ratio),
                "photometric_subspace_ratio",
                t.photometric_subspace_ratio,
                "must be in [0, 1)",
            );
            c.rule(
                (0.0..=1.0).contains(&t.photometric_constrained_weight),
                "photometric_constrained_weight",
                t.photometric_constrained_weight,
                "must be in [0, 1]",
            );
            c.rule(
                t.photometric_max_cost_increase >= 0.0 && t.photometric_max_cost_increase.is_finite(),
                "photometric_max_cost_increase",
                t.photometric_max_cost_increase,
                "must be >= 0",
            );
        });
    }
}

/// `iterations` lists one count per pyramid level: 1 to 5 levels.
fn pyramid_levels(c: &mut Checker, iterations: &[usize]) {
    c.rule(
        (1..=5).contains(&iterations.len()),
        "iterations",
        format!("{iterations:?}"),
        "must list 1 to 5 pyramid levels",
    );
}
