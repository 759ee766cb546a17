//! The command line's arguments (clap): one `Args` struct per command.

use crate::cli::fuse::FusePoses;
use clap::{Args, Parser, Subcommand};
use matchfuse::config::pipeline::MatchingMode;
use matchfuse::datasets::Layout;
use matchfuse::descriptor::Method;
use matchfuse::export::ExportFormat;
use matchfuse::registration::pair::{Correspondences, KeypointSampling, PairEstimator};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "matchfuse", version, about = "Offline RGB-D reconstruction around the 3DMatch descriptor", long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Run the pipeline on a scene: synth (if synthetic and not on disk) → ingest → fragments → features → matching → BA → global TSDF → export; up-to-date stages are skipped
    Run(RunArgs),
    /// Run the scene with matching geometry, colour and both (into <output>/compare/<mode>/) and print one table
    Compare(CompareArgs),
    /// Solve a bundle-adjustment problem file (as `run` writes to ba_problem.txt), or write a synthetic one
    Ba(BaArgs),
    /// Build the scene's fragments (tracked or given poses) into <output>/fragments
    Fragments(FragmentsArgs),
    /// Write a synthetic RGB-D sequence with exact ground truth
    Synth(SynthArgs),
    /// Detect a dataset folder's layout and print what it holds
    Info(InfoArgs),
    /// Check poses: warp depth into a frame GAP steps later, count agreement within a tolerance
    CheckPoses(CheckPosesArgs),
    /// Score a TUM-format trajectory against a reference the TUM RGB-D benchmark's way (timestamp association, rigid alignment, ATE and RPE)
    Ate(AteArgs),
    /// Fuse a sequence into one TSDF mesh (+ PNG preview) with given or tracked poses
    Fuse(FuseArgs),
    /// Export a finished run for other tools: the COLMAP text model, nerfstudio's transforms.json, Open3D pose graphs
    Export(ExportArgs),
    /// Read a PLY mesh or point cloud and print its counts and bounds as JSON
    PlyInfo(PlyInfoArgs),
    /// Register two fragment clouds (B onto A): keypoints, descriptors, matches, RANSAC, ICP, the verifier
    Register(RegisterArgs),
    /// Run one unit of one stage (for a workflow engine: workflow/Snakefile): atomic, idempotent, reading only what earlier units wrote
    Stage(StageArgs),
    /// Describe keypoints of a cloud (3DMatch, FPFH or spin images) into NumPy files: the descriptors and the keypoints
    Describe(DescribeCloudArgs),
    /// Train the 3DMatch descriptor network (self-supervised, from training scenes' fragments)
    Train(TrainArgs),
    /// Benchmarks: descriptor network throughput, keypoint matching (FPR at 95 % recall)
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
    /// Load and validate a scene or pipeline config and print the resolved values
    Check(CheckArgs),
}

#[derive(Args)]
pub struct RunArgs {
    /// Scene file (YAML)
    pub scene: PathBuf,
    /// Override `matching.mode`
    #[arg(long, value_enum)]
    pub mode: Option<MatchingMode>,
    /// Stop after this stage: for testing resume
    #[arg(long, hide = true, value_enum)]
    pub stop_after: Option<crate::stages::runner::StopAfter>,
}

#[derive(Args)]
pub struct CompareArgs {
    /// Scene file (YAML)
    pub scene: PathBuf,
    /// Modes to run, comma-separated
    #[arg(long, value_enum, value_delimiter = ',', default_value = "geometry,colour,both")]
    pub modes: Vec<MatchingMode>,
}

#[derive(Args)]
pub struct BaArgs {
    /// Problem file (text; see src/ba/mod.rs `write_text`)
    pub problem: PathBuf,
    /// Write a synthetic problem of POSES,LANDMARKS,OBSERVATIONS_PER_LANDMARK to PROBLEM instead
    #[arg(long)]
    pub generate: Option<String>,
    /// Levenberg–Marquardt iterations at most
    #[arg(allow_negative_numbers = true, long, default_value_t = 50)]
    pub iterations: usize,
    /// Write the solved poses (TUM text, the pose index as timestamp: index tx ty tz qx qy qz qw)
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Args)]
pub struct FragmentsArgs {
    /// Scene file (YAML)
    pub scene: PathBuf,
}

#[derive(Args)]
pub struct SynthArgs {
    /// Scene file with `source: synthetic: …`
    pub scene: PathBuf,
    /// Output folder (default: the scene's `source.synthetic.out` or `<output>/sequence`)
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Args)]
pub struct InfoArgs {
    /// Dataset folder
    pub dir: PathBuf,
    /// Force a layout instead of detecting it
    #[arg(long, value_enum)]
    pub layout: Option<Layout>,
    /// Frames sampled for the depth statistics
    #[arg(allow_negative_numbers = true, long, default_value_t = 16)]
    pub samples: usize,
    /// Print one JSON object
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct AteArgs {
    /// Estimated trajectory: `timestamp tx ty tz qx qy qz qw` lines (a run's trajectory.tum)
    pub estimate: PathBuf,
    /// Reference trajectory in the same format (a TUM sequence's groundtruth.txt)
    pub reference: PathBuf,
    /// Seconds added to the estimate's timestamps before association
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub offset: f64,
    /// Largest timestamp difference of an associated pair (seconds; TUM's 0.02)
    #[arg(long, default_value_t = matchfuse::eval::tum::MAX_DT_S)]
    pub max_difference: f64,
    /// Print one JSON object
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct CheckPosesArgs {
    /// Dataset folder with poses
    pub dir: PathBuf,
    /// Frame gap inside a sequence
    #[arg(allow_negative_numbers = true, long, default_value_t = 30)]
    pub gap: usize,
    /// Agreement tolerance in metres
    #[arg(allow_negative_numbers = true, long, default_value_t = 0.05)]
    pub tolerance: f64,
    /// Start a pair every N frames (1 = every frame)
    #[arg(allow_negative_numbers = true, long, default_value_t = 1)]
    pub every: usize,
    /// Use these poses instead of the dataset's: `.log` files whose
    /// block headers `i i n` name dataset frame indices (e.g. fragment_K.log)
    #[arg(long, num_args = 1..)]
    pub poses: Vec<PathBuf>,
    /// Force a layout instead of detecting it
    #[arg(long, value_enum)]
    pub layout: Option<Layout>,
    /// Print one JSON object
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct ExportArgs {
    /// The scene file of the finished run
    pub scene: PathBuf,
    /// Formats to write (repeatable, or comma-separated)
    #[arg(long = "format", value_enum, value_delimiter = ',', default_values_t = [ExportFormat::Colmap, ExportFormat::Nerfstudio, ExportFormat::Open3d])]
    pub formats: Vec<ExportFormat>,
    /// The run's result folder (default: the scene's output folder; `<output>/compare/MODE` for a compare run)
    #[arg(long)]
    pub result: Option<PathBuf>,
    /// Where to write (default: `<result>/export`, one subfolder per format)
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Args)]
pub struct FuseArgs {
    /// A scene file, or a dataset folder
    pub input: PathBuf,
    /// Frame range A..B (B exclusive), e.g. 0..50
    #[arg(long)]
    pub frames: Option<String>,
    /// Voxel size in metres (default: the pipeline's tsdf.voxel_size_m)
    #[arg(allow_negative_numbers = true, long)]
    pub voxel: Option<f64>,
    /// Truncation in metres (default: the pipeline's tsdf.truncation_m)
    #[arg(allow_negative_numbers = true, long)]
    pub trunc: Option<f64>,
    /// The dataset's poses, or our own tracking
    #[arg(long, value_enum, default_value = "given")]
    pub poses: FusePoses,
    /// Output mesh (.ply or .obj); the preview is written beside it
    #[arg(long, default_value = "mesh.ply")]
    pub out: PathBuf,
    /// Fuse in this many slabs of space, one volume at a time (the same mesh at about 1/N of the volume's memory; no preview)
    #[arg(long)]
    pub chunks: Option<usize>,
    /// Print the statistics as one JSON object
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct PlyInfoArgs {
    /// PLY file (ASCII or binary little-endian)
    pub file: PathBuf,
}

#[derive(Args)]
pub struct RegisterArgs {
    /// Fragment A (PLY point cloud, e.g. cloud_bin_0.ply)
    pub a: PathBuf,
    /// Fragment B
    pub b: PathBuf,
    /// Descriptor
    #[arg(long, value_enum, default_value = "3dmatch")]
    pub descriptor: Method,
    /// Keypoints per fragment
    #[arg(allow_negative_numbers = true, long, default_value_t = 5000)]
    pub keypoints: usize,
    #[arg(allow_negative_numbers = true, long, default_value_t = 1)]
    pub seed: u64,
    /// Network weights (default: the shipped model)
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Result .log (the transform mapping B into A; default register.log)
    #[arg(long, default_value = "register.log")]
    pub out: PathBuf,
    /// Ground truth to report the error against: a .log with one transform (B into A), or a
    /// trajectory of fragment poses (e.g. fragments.log) with --pair choosing A and B
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Keypoint sampling: random (the paper) or salient (the most curved quarter of the surface)
    #[arg(long, value_enum, default_value = "random")]
    pub sampling: KeypointSampling,
    /// Indices of A and B in the --truth trajectory
    #[arg(long, value_delimiter = ',')]
    pub pair: Option<Vec<usize>>,
    /// The depth sensor both fragments were fused from, fx,fy,cx,cy,width,height (default: the
    /// camera.txt beside each cloud, else the narrowest common sensor, 585,585,320,240,640,480)
    #[arg(long)]
    pub camera: Option<String>,
    /// The matches RANSAC sees: both (each keypoint's nearest neighbour, both ways) or mutual
    /// (mutual nearest neighbours only, the paper's)
    #[arg(long, value_enum, default_value = "both")]
    pub correspondences: Correspondences,
}

/// The stages `matchfuse stage` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StageName {
    /// Print the scene's name and output folder as JSON (what the workflow reads first)
    Plan,
    /// Synthesis (synthetic scenes), colour registration and ingest; the marker holds the fragment count
    Ingest,
    /// With --fragment K: fragment K built alone; without: the stage, gathering the built ones
    Fragments,
    /// With --fragment K: fragment K's features; without: the stage, gathering them
    Features,
    /// Candidate retrieval: the list of pairs to register; the marker holds their count
    Pairs,
    /// With --pairs A..B: candidates A..B registered; without: the stage, gathering the batches into pairs.json
    Matching,
    /// Line process and bundle adjustment
    Ba,
    /// Every frame re-aligned to the adjusted map
    Refine,
    /// The global TSDF's chunk plan (`global.chunks`); the marker holds the chunk count (1: one volume)
    Chunks,
    /// With --chunk C: chunk C of the global TSDF fused and meshed; without: the stage (the mesh, joined from the chunks, or of one volume)
    Fuse,
    /// Evaluation, report.json, report.html and the exports: what remains of `run`
    Evaluate,
}

#[derive(Args)]
pub struct StageArgs {
    pub name: StageName,
    /// Scene file (YAML)
    pub scene: PathBuf,
    /// One fragment (fragments, features)
    #[arg(long, conflicts_with = "pairs")]
    pub fragment: Option<usize>,
    /// One batch of candidate pairs, A..B (matching)
    #[arg(long, conflicts_with = "chunk")]
    pub pairs: Option<String>,
    /// One chunk of space (fuse), as the chunk plan numbers them
    #[arg(long, conflicts_with = "fragment")]
    pub chunk: Option<usize>,
}

#[derive(Args)]
pub struct DescribeCloudArgs {
    /// A fragment cloud (PLY), in the coordinates of the camera that saw it (FPFH and spin images orient normals towards the origin)
    pub cloud: PathBuf,
    /// Descriptor
    #[arg(long, value_enum, default_value = "3dmatch")]
    pub descriptor: Method,
    /// Keypoints: this many surface points drawn at random (seeded, as `register` draws fragment A's)
    #[arg(allow_negative_numbers = true, long, default_value_t = 5000)]
    pub keypoints: usize,
    #[arg(allow_negative_numbers = true, long, default_value_t = 1)]
    pub seed: u64,
    /// Network weights (default: the shipped model)
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Descriptors, a (keypoints, dimension) float32 `.npy`; the keypoints go beside it as `<stem>.keypoints.npy` ((keypoints, 3) float64)
    #[arg(long, default_value = "descriptors.npy")]
    pub out: PathBuf,
    /// Describe this many times and report the median time of one describe call (the descriptors are the same each time)
    #[arg(allow_negative_numbers = true, long, default_value_t = 1)]
    pub repeat: usize,
    /// Print one JSON object
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct TrainArgs {
    /// Training config (YAML), e.g. configs/train.yaml
    pub config: PathBuf,
}

#[derive(Args)]
pub struct CheckArgs {
    /// Scene file, or a pipeline config with --pipeline
    pub file: PathBuf,
    #[arg(long)]
    pub pipeline: bool,
}

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Colour features on frame pairs with known geometry: match precision and recall, ms per image (ours, or an external detector's output with --external)
    Sift(SiftArgs),
    /// Geometric registration (Choi et al. protocol): with --eval, score NAME.log in each scene folder;
    /// with --benchmark, register the listed pairs of the real 3DMatch benchmark's clouds; otherwise
    /// build each scene's fragments, register all pairs per descriptor and score them
    Registration(RegistrationArgs),
    /// Keypoint matching (3DMatch Table 1): FPR at 95 % recall per method, or score external logs
    Keypoints(KeypointsArgs),
    /// Where describing a cloud's keypoints with the 3DMatch network goes (density, index, frames, patches, forward), and whether the cloud's own downsample gives the same descriptors
    Describe(DescribeArgs),
    /// Forward patches/s of the 3DMatch network (random TDF patches unless --input)
    Convnet(ConvnetArgs),
}

#[derive(Args)]
pub struct SiftArgs {
    /// A scene with depth, colour and poses (e.g. a synthetic one)
    pub scene: PathBuf,
    /// Frame pairs
    #[arg(allow_negative_numbers = true, long, default_value_t = 20)]
    pub pairs: usize,
    /// Frames between the two images of a pair
    #[arg(allow_negative_numbers = true, long, default_value_t = 10)]
    pub gap: usize,
    /// Keypoints per image (strongest)
    #[arg(allow_negative_numbers = true, long, default_value_t = 1000)]
    pub features: usize,
    /// Ratio test
    #[arg(allow_negative_numbers = true, long, default_value_t = 0.8)]
    pub ratio: f32,
    /// DoG contrast threshold (as OpenCV's contrastThreshold); lower it so both detectors reach --features
    #[arg(allow_negative_numbers = true, long, default_value_t = 0.04)]
    pub contrast: f64,
    /// Double the image first (as OpenCV does)
    #[arg(long)]
    pub upsample: bool,
    /// A match is correct within this many pixels of the true projection
    #[arg(allow_negative_numbers = true, long, default_value_t = 3.0)]
    pub tolerance: f64,
    /// Write the image pair list here (for tools/bench_sift)
    #[arg(long)]
    pub list: Option<PathBuf>,
    /// Score an external detector's pair_K.txt and times.txt in this folder instead
    #[arg(long)]
    pub external: Option<PathBuf>,
    /// Name printed for the scored method
    #[arg(long, default_value = "matchfuse")]
    pub name: String,
}

#[derive(Args)]
pub struct RegistrationArgs {
    /// Scene folders holding gt.log, gt.info and the result log (with --eval), folders of benchmark
    /// clouds (with --benchmark), or scene files (YAML)
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// The inputs are 3DMatch benchmark clouds (cloud_bin_K.ply per scene folder)
    #[arg(long, conflicts_with = "eval")]
    pub benchmark: bool,
    /// With --benchmark: the ground-truth root (<scene>-evaluation/gt.log, 3DLoMatch/<scene>/gt.log;
    /// default: 3dmatch-benchmark-gt beside the clouds' root)
    #[arg(long, requires = "benchmark")]
    pub gt: Option<PathBuf>,
    /// With --benchmark: register every fragment pair, so the paper's precision counts the
    /// non-overlapping pairs too
    #[arg(long, requires = "benchmark")]
    pub all_pairs: bool,
    /// With --benchmark: the sensor of the clouds, fx,fy,cx,cy,width,height (default: each scene
    /// folder's camera.txt, else 585,585,320,240,640,480)
    #[arg(long, requires = "benchmark")]
    pub camera: Option<String>,
    /// With --benchmark: how a transform is estimated from the matches: ransac (the paper's) or
    /// sc2 (second-order spatial compatibility)
    #[arg(long, value_enum, default_value = "ransac", requires = "benchmark")]
    pub estimator: PairEstimator,
    /// With --benchmark: the matches RANSAC sees: both (each keypoint's nearest neighbour, both
    /// ways) or mutual (mutual nearest neighbours only, the paper's)
    #[arg(long, value_enum, default_value = "both", requires = "benchmark")]
    pub correspondences: Correspondences,
    /// The verifier's free-space limit: the largest share of a fragment's tested points an accepted
    /// alignment may put in the other's free space (calibrated on real scans; clean synthetic depth
    /// allows far less, e.g. 0.01)
    #[arg(allow_negative_numbers = true, long, default_value_t = matchfuse::registration::verify::MAX_FREE_SPACE)]
    pub max_free_space: f64,
    /// With --benchmark: only judge the ground truth's own alignments with the verifier (its
    /// calibration), registering nothing
    #[arg(long, requires = "benchmark")]
    pub truth_only: bool,
    /// With --benchmark: output folder (result logs, per-pair CSV, report.json)
    #[arg(long, default_value = "out/bench-3dmatch", requires = "benchmark")]
    pub out: PathBuf,
    /// Result log file name inside each folder (e.g. 3dmatch.log)
    #[arg(long)]
    pub eval: Option<String>,
    /// Methods, comma-separated
    #[arg(long, value_enum, default_value = "3dmatch,fpfh,spin", value_delimiter = ',')]
    pub methods: Vec<Method>,
    /// Keypoints per fragment
    #[arg(allow_negative_numbers = true, long, default_value_t = 5000)]
    pub keypoints: usize,
    /// Keypoint sampling, the same for every method: random (the paper) or salient (the most curved quarter of the surface)
    #[arg(long, value_enum, default_value = "random")]
    pub sampling: KeypointSampling,
    #[arg(allow_negative_numbers = true, long, default_value_t = 1)]
    pub seed: u64,
    /// Network weights (default: the shipped model)
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Print one JSON object
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct KeypointsArgs {
    /// Scenes to mine patch pairs from (default: the held-out test scenes)
    pub scenes: Vec<PathBuf>,
    /// Also mine from this real fragment set (3DMatch layout: cloud_bin_K.ply with cloud_bin_K.info.txt); repeatable
    #[arg(long = "fragment-set")]
    pub fragment_sets: Vec<PathBuf>,
    /// Patches (pairs × 2), 1:1 matches and non-matches
    #[arg(allow_negative_numbers = true, long, default_value_t = 30000)]
    pub patches: usize,
    #[arg(allow_negative_numbers = true, long, default_value_t = 1)]
    pub seed: u64,
    /// Methods, comma-separated
    #[arg(long, value_enum, default_value = "3dmatch,fpfh,spin", value_delimiter = ',')]
    pub methods: Vec<Method>,
    /// Network weights (default: the shipped model)
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Output folder for gt.log and METHOD.log (default out/bench-keypoints)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Cameras of a match at least this far apart (3DMatch: 1 m; short real captures need less)
    #[arg(allow_negative_numbers = true, long, default_value_t = 1.0)]
    pub min_camera_distance: f64,
    /// Score this distance log instead (with --labels)
    #[arg(long, requires = "labels")]
    pub log: Option<PathBuf>,
    /// Label log (1 = match, 0 = non-match) for --log
    #[arg(long, requires = "log")]
    pub labels: Option<PathBuf>,
    /// Print one JSON object
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct DescribeArgs {
    /// A fragment cloud (PLY), its camera at the origin
    pub cloud: PathBuf,
    #[arg(allow_negative_numbers = true, long, default_value_t = 5000)]
    pub keypoints: usize,
    /// Network weights (default: the shipped model)
    #[arg(long)]
    pub weights: Option<PathBuf>,
    #[arg(allow_negative_numbers = true, long, default_value_t = 3)]
    pub runs: usize,
    /// Also describe the cloud's voxel downsample at this size (metres, grid shifted by half a voxel) and match the two
    #[arg(allow_negative_numbers = true, long)]
    pub downsample: Option<f64>,
    #[arg(allow_negative_numbers = true, long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON object
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct ConvnetArgs {
    /// Width multiplier (1.0 = the paper's 64…512 channels); ignored with --weights
    #[arg(allow_negative_numbers = true, long, default_value_t = 0.25)]
    pub width: f64,
    /// Output channels of each conv instead of the paper's × width (with --pools); ignored with --weights
    #[arg(long, value_delimiter = ',')]
    pub channels: Vec<usize>,
    /// Convs (0-based) followed by a 2³ max-pool (default: the paper's 1)
    #[arg(long, value_delimiter = ',')]
    pub pools: Vec<usize>,
    /// Patches per batch (1 = one patch at a time, threads inside the GEMMs)
    #[arg(allow_negative_numbers = true, long, default_value_t = 64)]
    pub batch: usize,
    /// Patches per run
    #[arg(allow_negative_numbers = true, long, default_value_t = 256)]
    pub patches: usize,
    #[arg(allow_negative_numbers = true, long, default_value_t = 3)]
    pub runs: usize,
    /// Weights file (.mfnet or Marvin .marvin)
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Save the weights used (for a peer to load)
    #[arg(long)]
    pub save_weights: Option<PathBuf>,
    /// Raw f32 LE patches (30³ each) to describe
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Write the descriptors as raw f32 LE
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// Print one JSON object
    #[arg(long)]
    pub json: bool,
}
