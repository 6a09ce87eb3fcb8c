//! The command line, as clap derives only. Each subcommand's arguments are turned into library
//! calls by the file of the same name in `commands/`.

use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

/// sinmdm: learn the motion motifs of ONE animation clip of any skeleton and synthesize endless,
/// varied, editable motion from it (Single Motion Diffusion, Raab et al., ICLR 2024).
#[derive(Debug, Parser)]
#[command(name = "sinmdm", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Show a clip's skeleton, channels, frames, frame rate, units, up axis and contact joints.
    #[command(
        after_help = "Example:\n  sinmdm inspect data/cmu_12_01_walk.bvh\n  sinmdm inspect walk.bvh --json"
    )]
    Inspect(InspectArgs),
    /// Convert a clip: BVH → BVH (resampled, rescaled, re-oriented) or BVH → glTF (.glb/.gltf).
    #[command(
        after_help = "Example:\n  sinmdm convert data/cmu_12_01_walk.bvh walk.glb\n  sinmdm convert walk.bvh walk30.bvh --fps 30"
    )]
    Convert(ConvertArgs),
    /// Train a model on one clip.
    #[command(
        after_help = "Example:\n  sinmdm train data/cmu_12_01_walk.bvh -o walk.model --preset fast --minutes 10"
    )]
    Train(TrainArgs),
    /// Generate new motion from a trained model.
    #[command(
        after_help = "Example:\n  sinmdm generate walk.model -o walk_new.bvh --seconds 10\n  sinmdm generate walk.model -o walk_new.glb --count 4"
    )]
    Generate(GenerateArgs),
    /// Place N different motions on a grid in ONE scene (glTF), or write them as a folder of BVH.
    #[command(
        after_help = "Examples:\n  sinmdm crowd walk.model -o crowd.glb --count 16 --seconds 8\n  sinmdm crowd walk.model -o crowd --count 4 --spacing 2.5 --format bvh   # crowd/crowd_00.bvh …"
    )]
    Crowd(CrowdArgs),
    /// In-betweening: keep frame ranges of a reference clip, synthesize the gaps between them.
    #[command(
        after_help = "Examples:\n  sinmdm inbetween walk.model --ref walk.bvh -o inb.bvh --keep 0-1.0s,3.0s-end\n  sinmdm inbetween walk.model --ref other_walk.bvh -o inb.glb   # keeps the first and last quarter\n\nRanges are START-END with END excluded, in the reference's own frames (0-30,60-end) or in\nseconds (0-1.0s,3.0s-end); 'end' is the last frame. The output is written at the model's\nframe rate."
    )]
    Inbetween(InbetweenArgs),
    /// Expansion: synthesize motion before and/or after a reference clip, keeping the clip.
    #[command(
        after_help = "Examples:\n  sinmdm expand walk.model --ref walk.bvh -o longer.bvh --before 2s --after 2s\n  sinmdm expand walk.model --ref walk.bvh -o lead_in.bvh --before 45   # 45 model frames\n\nWithout --before/--after, 15% of the reference's length is added on each side."
    )]
    Expand(ExpandArgs),
    /// Spatial composition: chosen joints follow a reference clip, the model synthesizes the rest.
    #[command(
        after_help = "Examples:\n  sinmdm compose walk.model --ref wave.bvh -o wave_walk.bvh --joints 'Spine*,Neck,Head,*Arm*,*Hand*'\n  sinmdm compose walk.model --ref wave.bvh -o out.bvh --joints upper-body --keep 0-0.5s\n  sinmdm compose walk.model --ref path.bvh -o out.bvh --trajectory\n\nJoints are names, globs (* and ?, case-insensitive) or the presets upper-body / lower-body\n(derived from the skeleton: the hip branches with and without contact joints)."
    )]
    Compose(ComposeArgs),
    /// Harmonization / style transfer (ILVR): the content's coarse motion in the model's style.
    #[command(
        after_help = "Examples:\n  sinmdm harmonize --style zombie.model --content walk.bvh -o zombie_walk.bvh\n  sinmdm harmonize --style walk.model --content wave.bvh -o out.bvh --joints '*Arm*' --keep 1s-3s\n\nWith neither --keep nor --joints the whole content is transferred. With them, that part of the\ncontent is pasted onto a motion of the model and the result harmonized."
    )]
    Harmonize(HarmonizeArgs),
    /// Draw a clip as a stick figure: an animated GIF or a PNG contact sheet.
    #[command(
        after_help = "Examples:\n  sinmdm render data/cmu_12_01_walk.bvh -o walk.gif\n  sinmdm render walk.bvh -o sheet.png --frames 8\n  sinmdm render walk.bvh --compare out_00.bvh out_01.bvh -o compare.gif --view side"
    )]
    Render(RenderArgs),
    /// Time one training step and one sampling step (compare with shared/bench/pytorch_step.py).
    #[command(
        after_help = "Example:\n  sinmdm bench step --batch 64 --frames 128 --channels 174 --json"
    )]
    Bench(BenchArgs),
    /// Score motion against its training clip with the paper's metrics and the fidelity metrics.
    #[command(
        after_help = "Examples:\n  sinmdm eval walk.model --gt data/cmu_12_01_walk.bvh --samples 20 --json\n  sinmdm eval --gt walk.bvh out_00.bvh out_01.bvh\n  sinmdm eval --gt walk.bvh genmm/s*.bvh --sample-fps 30\n  sinmdm eval --features gt.npy samples.npy"
    )]
    Eval(EvalArgs),
}

/// How a BVH file is read and brought to metres, Y-up.
#[derive(Debug, Args, Clone)]
pub struct ClipArgs {
    /// Up axis of the file: x, y, z, -x, -y, -z or auto.
    #[arg(long, default_value = "auto")]
    pub up_axis: String,
    /// Metres per file unit (e.g. 0.01 for centimetres); default: detected from the skeleton height.
    #[arg(long, visible_alias = "scale")]
    pub unit_scale: Option<f64>,
    /// Drop a T-pose reference first frame: auto, none, or a number of frames.
    #[arg(long, default_value = "auto")]
    pub trim_start: String,
    /// How position channels on non-root joints are read: auto, absolute or delta.
    #[arg(long, default_value = "auto")]
    pub joint_translation: String,
    /// Treat a `Frames:` count that disagrees with the rows as an error.
    #[arg(long)]
    pub strict: bool,
}

/// `sinmdm inspect`
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// The BVH file.
    pub clip: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// How the clip is read.
    #[command(flatten)]
    pub clip_args: ClipArgs,
    /// Contact joints by name (comma-separated); default: detected.
    #[arg(long, value_delimiter = ',')]
    pub contact_joints: Vec<String>,
    /// Write our forward kinematics of every frame to this JSON file instead of the report
    /// (BVH: file units and axes, all frames; .glb/.gltf input: metres, Y-up).
    #[arg(long, value_name = "OUT.json")]
    pub fk_json: Option<PathBuf>,
}

/// Output format of motion files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// BVH with the source's channel layout, names and frame time.
    Bvh,
    /// Binary glTF.
    Glb,
    /// glTF JSON with an embedded buffer.
    Gltf,
}

/// `sinmdm convert`
#[derive(Debug, Args)]
pub struct ConvertArgs {
    /// The BVH file to read.
    pub input: PathBuf,
    /// The file to write (.bvh, .glb or .gltf).
    pub output: PathBuf,
    /// Output frame rate: a number or `native` (default: native).
    #[arg(long, default_value = "native")]
    pub fps: String,
    /// Output format (default: from the extension).
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// Write BVH in metres, Y-up instead of the file's own units and axes.
    #[arg(long)]
    pub output_metres: bool,
    /// glTF: write a skeleton only, no proxy mesh.
    #[arg(long)]
    pub no_mesh: bool,
    /// How the clip is read.
    #[command(flatten)]
    pub clip_args: ClipArgs,
}

/// Compute device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DeviceArg {
    /// The pure-Rust CPU backend (Flex).
    Cpu,
    /// wgpu (needs the `wgpu` cargo feature).
    Wgpu,
    /// CUDA (needs the `cuda` cargo feature).
    Cuda,
}

/// Training presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Preset {
    /// The paper's recipe (width 256, batch 64, 60k steps): hours on a CPU.
    Paper,
    /// The CPU recipe: minutes on a laptop (its receptive field grows with the clip: 51 frames,
    /// 85 from 189 frames).
    Fast,
    /// Seconds; for tests and smoke runs.
    Tiny,
}

/// `sinmdm train`
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// The BVH clip to learn.
    pub clip: PathBuf,
    /// The model file to write.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Training recipe.
    #[arg(long, value_enum, default_value = "fast")]
    pub preset: Preset,
    /// Number of optimizer steps (default: the preset's).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Copies of the clip per batch (default: the preset's).
    #[arg(long)]
    pub batch: Option<usize>,
    /// Learning rate (default: the preset's).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Per-step learning-rate decay γ (lr·γ^step; default: the preset's, `1` = constant).
    #[arg(long)]
    pub lr_gamma: Option<f64>,
    /// Decay of the exponential moving average of the weights that sampling uses (default: the
    /// preset's; `0` = off, sample the raw weights as the reference does).
    #[arg(long)]
    pub ema: Option<f64>,
    /// Network width (default: the preset's).
    #[arg(long)]
    pub width: Option<usize>,
    /// Train on random crops of N frames (default: the preset's; `0` = the whole clip).
    #[arg(long)]
    pub crop: Option<usize>,
    /// Dropout probability inside the residual blocks (default: the preset's).
    #[arg(long)]
    pub dropout: Option<f64>,
    /// Dilations of the three ResBlocks' second convolutions, e.g. `2,4,8` (default: the
    /// preset's; `1,1,1` is the paper's network, a 23-frame receptive field; `2,4,8` gives 45
    /// frames, `2,5,10` (the fast preset below 189 frames) 51, `4,10,20` (the fast preset from
    /// 189 frames, with 128-frame crops, batch 8, dropout 0.5) 85, same parameters). Only the
    /// dilations change: the old recipe on a long clip also needs `--crop 96 --batch 11
    /// --dropout 0.3`.
    #[arg(long, value_name = "D1,D2,D3", value_delimiter = ',')]
    pub dilations: Option<Vec<usize>>,
    /// Random temporal resize of the clip per step (×U(0.75, 1.25), the reference's
    /// augmentation): `on` or `off` (default: the preset's). Off keeps the clip's own tempo.
    #[arg(long, value_name = "on|off", value_parser = parse_on_off)]
    pub augment: Option<bool>,
    /// Loss weighting over t: weight each timestep's x0 loss by min(SNR, γ) (Min-SNR-γ, e.g. 5;
    /// default: the preset's, uniform; `0` = uniform).
    #[arg(long, value_name = "GAMMA")]
    pub min_snr: Option<f64>,
    /// Model frame rate: a number or `native`.
    #[arg(long, default_value = "30")]
    pub fps: String,
    /// Contact joints by name (comma-separated); default: detected.
    #[arg(long, value_delimiter = ',')]
    pub contact_joints: Vec<String>,
    /// Contact speed threshold in m/s.
    #[arg(long, default_value_t = 0.54)]
    pub contact_speed: f64,
    /// Compute device.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: DeviceArg,
    /// Time budget for this command, in minutes: training stops before a step that would end
    /// past it and writes the model with the steps done so far, plus a checkpoint that
    /// `--resume` continues to the recipe's steps (default: no budget, all the steps).
    #[arg(long, value_name = "MINUTES", value_parser = parse_minutes)]
    pub minutes: Option<f64>,
    /// Continue from the checkpoint next to the output (`OUTPUT.ckpt`).
    #[arg(long)]
    pub resume: bool,
    /// Save a checkpoint every N steps (0: only at the end).
    #[arg(long, default_value_t = 500)]
    pub checkpoint_every: usize,
    /// Random seed.
    #[arg(long, default_value_t = 10)]
    pub seed: u64,
    /// How the clip is read.
    #[command(flatten)]
    pub clip_args: ClipArgs,
}

/// Samplers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SamplerArg {
    /// SDE-DPM-Solver++(2M): the ancestral step with a second-order correction, on 50
    /// quadratically spaced steps unless --steps (the default: closer to the full chain than ddpm
    /// on 100).
    Dpm2mSde,
    /// Ancestral DDPM on 100 respaced steps unless --steps (1000 = the paper's full chain).
    Ddpm,
    /// DDIM, eta = 0, on 50 respaced steps unless --steps.
    Ddim,
}

/// `sinmdm generate`
#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// The model file.
    pub model: PathBuf,
    /// The file to write (.bvh, .glb or .gltf); with --count > 1 and BVH, a number is appended.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Length in seconds (default: the training clip's length).
    #[arg(long, conflicts_with = "frames", allow_negative_numbers = true)]
    pub seconds: Option<f64>,
    /// Length in frames at the model frame rate.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Number of motions.
    #[arg(long, default_value_t = 1)]
    pub count: usize,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sampler.
    #[arg(long, value_enum, default_value = "dpm2m-sde")]
    pub sampler: SamplerArg,
    /// Denoising steps (default: 50 for dpm2m-sde and ddim, 100 respaced steps for ddpm; ddpm
    /// with 1000 = the full ancestral chain).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Sample as the reference does, without projecting the prediction x̂0 at every step onto
    /// values the representation can hold (6D rotations orthonormalized, contact labels clamped
    /// to [0, 1], pads 0).
    #[arg(long)]
    pub no_project: bool,
    /// Output format (default: from the extension).
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// Compute device.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: DeviceArg,
    /// Also write a stick-figure GIF of the motion(s) next to the output (`OUT.gif`).
    #[arg(long)]
    pub preview: bool,
}

/// `sinmdm bench`
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// What to benchmark.
    #[command(subcommand)]
    pub what: BenchWhat,
}

/// Benchmarks.
#[derive(Debug, Subcommand)]
pub enum BenchWhat {
    /// One training step (forward + backward + AdamW) and one sampling step (batch 1).
    Step(BenchStepArgs),
    /// Run a benchmark manifest: train (or reuse) each clip × preset, sample, score, write tables.
    #[command(
        after_help = "Example:\n  sinmdm bench run bench/manifest.toml\n  sinmdm bench run bench/manifest_quick.toml --quick --out /tmp/bench"
    )]
    Run(BenchRunArgs),
}

/// `sinmdm bench step`
#[derive(Debug, Args)]
pub struct BenchStepArgs {
    /// Batch size of the training step.
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// Frames.
    #[arg(long, default_value_t = 128)]
    pub frames: usize,
    /// Feature channels.
    #[arg(long, default_value_t = 174)]
    pub channels: usize,
    /// Network width.
    #[arg(long, default_value_t = 256)]
    pub width: usize,
    /// Timed iterations (after one warm-up).
    #[arg(long, default_value_t = 5)]
    pub iters: usize,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Compute device.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: DeviceArg,
    /// A baseline step server to alternate with, step by step (e.g. `python3
    /// bench/pytorch_pair.py`; run through the shell with --batch, --frames, --channels,
    /// --width and --threads appended): the output then adds each step's ratio to the
    /// baseline's step beside it in time.
    #[arg(long, value_name = "CMD")]
    pub baseline_cmd: Option<String>,
    /// Alternating pairs of training steps (and of sampling turns) with --baseline-cmd.
    #[arg(long, default_value_t = 15, requires = "baseline_cmd",
          value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=10_000))]
    pub pairs: usize,
    /// Pause before each turn, so the other program's threads have gone idle (ms).
    #[arg(long, default_value_t = 100, requires = "baseline_cmd")]
    pub pause_ms: u64,
}

/// Which averaging protocol `sinmdm eval` follows (METRICS.md §10).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ProtocolArg {
    /// SinMDM: 20 samples of 2M frames, seed 10.
    Sinmdm,
    /// GANimator: 200 samples of 2M frames.
    Ganimator,
}

/// `sinmdm eval`
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A model file (with --gt: sample, then score), or BVH sample files (with --gt: score them).
    pub inputs: Vec<PathBuf>,
    /// The ground-truth clip (BVH).
    #[arg(long, conflicts_with = "features")]
    pub gt: Option<PathBuf>,
    /// Raw feature arrays: the GT `[T, D]` then one or more sample files `[S, T, D]` or `[T, D]`
    /// (.npy float32/float64, C order, or .safetensors).
    #[arg(long, num_args = 2.., value_names = ["GT", "SAMPLES"])]
    pub features: Vec<PathBuf>,
    /// Tensor name inside .safetensors files (default: the first tensor of each file).
    #[arg(long)]
    pub key: Option<String>,
    /// Largest lag the periodicity metrics compare, in frames (default: half the shorter of the
    /// GT and the samples). A smaller lag asks whether the rhythm holds over that span only.
    #[arg(long, value_name = "FRAMES")]
    pub periodicity_max_lag: Option<usize>,
    /// --features: drop this many trailing channels (6 for a raw sinmdm representation).
    #[arg(long, default_value_t = 0)]
    pub drop_last: usize,
    /// --features: channels holding contact labels (comma-separated), for contact validity.
    #[arg(long, value_delimiter = ',')]
    pub contact_channels: Vec<usize>,
    /// Averaging protocol (sets the default sample count).
    #[arg(long, value_enum, default_value = "sinmdm")]
    pub protocol: ProtocolArg,
    /// Number of samples to draw (model mode; default: 20, or 200 for --protocol ganimator).
    #[arg(long)]
    pub samples: Option<usize>,
    /// Sample length: `2x` (twice the GT, the protocol), a number of frames, or seconds (`12s`).
    #[arg(long, default_value = "2x")]
    pub length: String,
    /// Seed of the sampling noise (model mode) and of the intra-diversity offsets.
    #[arg(long, default_value_t = 10)]
    pub seed: u64,
    /// Sampler (the paper's protocol is ddpm with all 1000 steps: `--sampler ddpm --steps 1000`).
    #[arg(long, value_enum, default_value = "dpm2m-sde")]
    pub sampler: SamplerArg,
    /// Denoising steps (default: 50 for dpm2m-sde and ddim, 100 respaced steps for ddpm; ddpm
    /// with 1000 = the full ancestral chain).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Model mode: sample as the reference does, without projecting the prediction x̂0 at every
    /// step onto values the representation can hold (6D rotations orthonormalized, contact
    /// labels clamped to [0, 1], pads 0).
    #[arg(long)]
    pub no_project: bool,
    /// BVH mode: frame rate both GT and samples are resampled to: a number or `native`.
    #[arg(long, default_value = "30")]
    pub fps: String,
    /// BVH mode: the samples' real frame rate, overriding their `Frame Time` (GenMM writes 1.0).
    #[arg(long)]
    pub sample_fps: Option<f64>,
    /// BVH mode: contact joints by name (comma-separated); default: detected on the GT.
    #[arg(long, value_delimiter = ',')]
    pub contact_joints: Vec<String>,
    /// BVH mode: contact speed threshold in m/s.
    #[arg(long, default_value_t = 0.54)]
    pub contact_speed: f64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also write the JSON report to this file.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Compute device (model mode).
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: DeviceArg,
    /// How the GT and BVH samples are read (BVH mode; a model uses its own stored preprocessing).
    #[command(flatten)]
    pub clip_args: ClipArgs,
}

/// `sinmdm bench run`
#[derive(Debug, Args)]
pub struct BenchRunArgs {
    /// The benchmark manifest (TOML).
    pub manifest: PathBuf,
    /// Run the manifest's small `[quick]` variant (tiny preset, 2 clips, few samples), for CI.
    #[arg(long)]
    pub quick: bool,
    /// Folder for the .md, .csv, .json and radar .png (default: `results/` next to the manifest).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Folder of cached models (default: `cache/` next to the manifest).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Retrain even when a cached model exists.
    #[arg(long)]
    pub no_cache: bool,
    /// Compute device.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: DeviceArg,
}

/// `sinmdm render`
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// The clip to draw (.bvh, .glb or .gltf).
    pub input: PathBuf,
    /// The image to write: .gif (animation) or .png (contact sheet).
    #[arg(short, long)]
    pub output: PathBuf,
    /// More clips to draw side by side, at the same scale.
    #[arg(long, num_args = 1..)]
    pub compare: Vec<PathBuf>,
    /// Camera: auto (side-on to the travel, or three-quarter front), front (+Z), side (+X), top.
    #[arg(long, default_value = "auto")]
    pub view: String,
    /// Camera azimuth, degrees (0: from +Z, 90: from +X); overrides that of --view.
    #[arg(long, allow_negative_numbers = true)]
    pub azimuth: Option<f64>,
    /// Camera elevation, degrees (90: from above); overrides that of --view.
    #[arg(long, allow_negative_numbers = true)]
    pub elevation: Option<f64>,
    /// Contact sheet of N evenly spaced frames (.png output; default 8).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Image width, pixels (default: follows the motion's aspect ratio).
    #[arg(long)]
    pub width: Option<u32>,
    /// Image height, pixels (default: 320 per GIF panel, 260 per sheet row).
    #[arg(long)]
    pub height: Option<u32>,
    /// GIF frame rate (default: the clip's, or a whole fraction of it up to 50 fps).
    #[arg(long)]
    pub fps: Option<f64>,
    /// GIF camera: auto (follow the root when the motion travels far), fixed or follow.
    #[arg(long, default_value = "auto")]
    pub camera: String,
    /// glTF input: which animation (index; default the first).
    #[arg(long)]
    pub animation: Option<usize>,
    /// How BVH input is read.
    #[command(flatten)]
    pub clip_args: ClipArgs,
}

/// Sampling and output settings shared by the application commands.
#[derive(Debug, Args, Clone)]
pub struct SampleArgs {
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sampler.
    #[arg(long, value_enum, default_value = "dpm2m-sde")]
    pub sampler: SamplerArg,
    /// Denoising steps (default: 50 for dpm2m-sde and ddim, 100 respaced steps for ddpm; ddpm
    /// with 1000 = the full ancestral chain).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Sample as the reference does, without projecting the prediction x̂0 at every step onto
    /// values the representation can hold (6D rotations orthonormalized, contact labels clamped
    /// to [0, 1], pads 0).
    #[arg(long)]
    pub no_project: bool,
    /// Output format: bvh, glb or gltf (default: from the extension).
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// Compute device.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: DeviceArg,
}

/// `sinmdm crowd`
#[derive(Debug, Args)]
pub struct CrowdArgs {
    /// The model file.
    pub model: PathBuf,
    /// The scene to write (.glb/.gltf), or with --format bvh a folder of BVH files.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Number of members.
    #[arg(long)]
    pub count: usize,
    /// Grid spacing in metres (default: 1.2 × the body's rest height).
    #[arg(long)]
    pub spacing: Option<f64>,
    /// Length in seconds (default: the training clip's length).
    #[arg(long, conflicts_with = "frames", allow_negative_numbers = true)]
    pub seconds: Option<f64>,
    /// Length in frames at the model frame rate.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Seed, sampler, format, device.
    #[command(flatten)]
    pub sample: SampleArgs,
}

/// `sinmdm inbetween`
#[derive(Debug, Args)]
pub struct InbetweenArgs {
    /// The model file.
    pub model: PathBuf,
    /// The reference clip (BVH, the model's skeleton).
    #[arg(long = "ref", value_name = "REF.bvh")]
    pub reference: PathBuf,
    /// The file to write (.bvh, .glb or .gltf); with --count > 1 and BVH, a number is appended.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Frame ranges kept from the reference (default: the first and last quarter).
    #[arg(long, value_name = "RANGES")]
    pub keep: Option<String>,
    /// Number of results.
    #[arg(long, default_value_t = 1)]
    pub count: usize,
    /// Seed, sampler, format, device.
    #[command(flatten)]
    pub sample: SampleArgs,
    /// How the reference is read (default: the model's units and axes).
    #[command(flatten)]
    pub clip_args: ClipArgs,
}

/// `sinmdm expand`
#[derive(Debug, Args)]
pub struct ExpandArgs {
    /// The model file.
    pub model: PathBuf,
    /// The reference clip (BVH, the model's skeleton).
    #[arg(long = "ref", value_name = "REF.bvh")]
    pub reference: PathBuf,
    /// The file to write (.bvh, .glb or .gltf); with --count > 1 and BVH, a number is appended.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Motion to add before the reference: seconds (2s) or model frames (60).
    #[arg(long, value_name = "LENGTH")]
    pub before: Option<String>,
    /// Motion to add after the reference: seconds (2s) or model frames (60).
    #[arg(long, value_name = "LENGTH")]
    pub after: Option<String>,
    /// Number of results.
    #[arg(long, default_value_t = 1)]
    pub count: usize,
    /// Seed, sampler, format, device.
    #[command(flatten)]
    pub sample: SampleArgs,
    /// How the reference is read (default: the model's units and axes).
    #[command(flatten)]
    pub clip_args: ClipArgs,
}

/// `sinmdm compose`
#[derive(Debug, Args)]
pub struct ComposeArgs {
    /// The model file.
    pub model: PathBuf,
    /// The reference clip (BVH, the model's skeleton).
    #[arg(long = "ref", value_name = "REF.bvh")]
    pub reference: PathBuf,
    /// The file to write (.bvh, .glb or .gltf); with --count > 1 and BVH, a number is appended.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Joints that follow the reference: names, globs or upper-body / lower-body.
    #[arg(long, value_name = "JOINTS")]
    pub joints: Option<String>,
    /// Frame ranges taken whole from the reference.
    #[arg(long, value_name = "RANGES")]
    pub keep: Option<String>,
    /// Keep the reference's root path (root rotation and ground velocity).
    #[arg(long)]
    pub trajectory: bool,
    /// Number of results.
    #[arg(long, default_value_t = 1)]
    pub count: usize,
    /// Seed, sampler, format, device.
    #[command(flatten)]
    pub sample: SampleArgs,
    /// How the reference is read (default: the model's units and axes).
    #[command(flatten)]
    pub clip_args: ClipArgs,
}

/// `sinmdm harmonize`
#[derive(Debug, Args)]
pub struct HarmonizeArgs {
    /// The model trained on the style clip.
    #[arg(long, value_name = "MODEL")]
    pub style: PathBuf,
    /// The content clip (BVH, the model's skeleton).
    #[arg(long, value_name = "CONTENT.bvh")]
    pub content: PathBuf,
    /// The file to write (.bvh, .glb or .gltf); with --count > 1 and BVH, a number is appended.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Partial: frame ranges of the content to harmonize.
    #[arg(long, value_name = "RANGES")]
    pub keep: Option<String>,
    /// Partial: joints of the content to harmonize (names, globs, upper-body / lower-body).
    #[arg(long, value_name = "JOINTS")]
    pub joints: Option<String>,
    /// Number of results.
    #[arg(long, default_value_t = 1)]
    pub count: usize,
    /// Seed, sampler, format, device.
    #[command(flatten)]
    pub sample: SampleArgs,
    /// How the content is read (default: the model's units and axes).
    #[command(flatten)]
    pub clip_args: ClipArgs,
}

/// A positive, finite number of minutes.
fn parse_minutes(v: &str) -> Result<f64, String> {
    match v.parse::<f64>() {
        Ok(m) if m.is_finite() && m > 0.0 => Ok(m),
        _ => Err(format!("expected a positive number of minutes, got `{v}`")),
    }
}

/// `on`/`off` (also `true`/`false`, `yes`/`no`, `1`/`0`).
fn parse_on_off(v: &str) -> Result<bool, String> {
    match v.to_ascii_lowercase().as_str() {
        "on" | "true" | "yes" | "1" => Ok(true),
        "off" | "false" | "no" | "0" => Ok(false),
        _ => Err(format!("expected `on` or `off`, got `{v}`")),
    }
}
