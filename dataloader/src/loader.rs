//! Frame loading for training and evaluation: the camera JPEGs of a frame read from a
//! [`FrameSource`], decoded and warped by the [`ImagePipeline`] (training augmentation drawn from
//! the stream's per-group seed), and a background [`StepPrefetcher`] that runs a copy of the
//! stream sampler ahead of the step loop.

use std::sync::Arc;
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::image_pipeline::{AugParams, ImageError, ImagePipeline, ProcessedImage, StageTimes};
use crate::prefetch::Prefetcher;
use crate::source::{FrameSource, SourceError};
use crate::stream::{SlotFrame, StreamSampler};

/// Failure to load a frame.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The JPEG could not be read.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// The JPEG could not be decoded.
    #[error("{file}: {source}")]
    Image {
        /// The camera file.
        file: String,
        /// Decoder error.
        source: ImageError,
    },
}

/// The images of one frame, ready for batching.
#[derive(Debug, Clone)]
pub struct LoadedFrame {
    /// Which frame and slot.
    pub frame: SlotFrame,
    /// One image per camera, in `Sample::cameras` order.
    pub images: Vec<ProcessedImage>,
    /// The augmentation used (identical for every camera of the frame).
    pub aug: AugParams,
    /// Lidar points `[x, y, z]` (training only, when the source has them): the dense depth
    /// targets.
    pub lidar: Option<Vec<[f32; 3]>>,
}

/// Per-stage time of loading (seconds, summed over cameras).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct LoadTimes {
    /// Reading the JPEG bytes.
    pub read: f64,
    /// Decoding.
    pub decode: f64,
    /// Warp and normalisation.
    pub warp: f64,
}

/// Loads frame `f` of `source`. With `train`, the augmentation comes from `f.aug_seed`;
/// otherwise the evaluation geometry is used. Cameras are decoded in parallel.
///
/// # Errors
/// [`LoadError`] naming the camera file.
pub fn load_frame(
    source: &dyn FrameSource,
    pipeline: &ImagePipeline,
    f: &SlotFrame,
    train: bool,
) -> Result<(LoadedFrame, LoadTimes), LoadError> {
    let sample = &source.samples()[f.frame];
    let cams = &sample.cameras;
    let (w, h) = cams.first().map(|c| (c.width, c.height)).unwrap_or((1, 1));
    let aug = if train {
        pipeline.sample_params(f.aug_seed, w, h)
    } else {
        pipeline.eval_params(w, h)
    };
    let results: Vec<Result<(ProcessedImage, LoadTimes), LoadError>> = (0..cams.len())
        .into_par_iter()
        .map(|c| {
            let t0 = Instant::now();
            let bytes = source.jpeg(f.frame, c)?;
            let read = t0.elapsed().as_secs_f64();
            let mut st = StageTimes::default();
            let img =
                pipeline
                    .process_timed(&bytes, &aug, &mut st)
                    .map_err(|e| LoadError::Image {
                        file: cams[c].filename.clone(),
                        source: e,
                    })?;
            Ok((
                img,
                LoadTimes {
                    read,
                    decode: st.decode,
                    warp: st.warp,
                },
            ))
        })
        .collect();
    let mut images = Vec::with_capacity(cams.len());
    let mut t = LoadTimes::default();
    for r in results {
        let (img, lt) = r?;
        t.read += lt.read;
        t.decode += lt.decode;
        t.warp += lt.warp;
        images.push(img);
    }
    let lidar = if train {
        let t0 = Instant::now();
        let points = source.lidar_points(f.frame)?;
        t.read += t0.elapsed().as_secs_f64();
        points
    } else {
        None
    };
    Ok((
        LoadedFrame {
            frame: *f,
            images,
            aug,
            lidar,
        },
        t,
    ))
}

/// One step's frames for a range of global slots, loaded in the background.
pub struct StepPrefetcher {
    inner: Prefetcher<Result<Vec<LoadedFrame>, LoadError>>,
}

impl StepPrefetcher {
    /// Starts loading steps from `sampler`'s current position (the sampler is moved into the
    /// thread; the caller keeps its own copy for the authoritative state), keeping at most
    /// `capacity` steps ready.
    pub fn spawn(
        source: Arc<dyn FrameSource>,
        pipeline: ImagePipeline,
        mut sampler: StreamSampler,
        slots: std::ops::Range<usize>,
        train: bool,
        capacity: usize,
    ) -> Self {
        let inner = Prefetcher::spawn(capacity, move || {
            let frames = sampler.next_step();
            let out: Result<Vec<LoadedFrame>, LoadError> = frames[slots.clone()]
                .iter()
                .map(|f| load_frame(source.as_ref(), &pipeline, f, train).map(|(l, _)| l))
                .collect();
            Some(out)
        });
        Self { inner }
    }

    /// The next step's frames (blocks until ready).
    pub fn next(&mut self) -> Option<Result<Vec<LoadedFrame>, LoadError>> {
        self.inner.next()
    }
}

/// Result of [`bench_loader`].
#[derive(Debug, Clone, Serialize)]
pub struct LoaderBench {
    /// `"loader"`.
    pub bench: &'static str,
    /// Frames loaded.
    pub samples: usize,
    /// Images per frame.
    pub images_per_sample: usize,
    /// Frames per second, sequential (one frame after another, cameras in parallel).
    pub samples_per_s: f64,
    /// Frames per second through the background prefetcher (what training sees).
    pub prefetched_samples_per_s: f64,
    /// Per-frame milliseconds per stage (summed over cameras).
    pub read_ms: f64,
    /// Decode milliseconds per frame.
    pub decode_ms: f64,
    /// Warp + normalise milliseconds per frame.
    pub warp_ms: f64,
    /// Input size.
    pub input: [u32; 2],
}

/// Measures loading throughput over the first `n` frames of `source` (training augmentation).
///
/// # Errors
/// The first frame that fails to load.
pub fn bench_loader(
    source: Arc<dyn FrameSource>,
    pipeline: &ImagePipeline,
    n: usize,
) -> Result<LoaderBench, LoadError> {
    let n = n.min(source.samples().len()).max(1);
    let frames: Vec<SlotFrame> = (0..n)
        .map(|i| SlotFrame {
            global_slot: 0,
            frame: i % source.samples().len(),
            group: 0,
            epoch: 0,
            pos: i,
            new_group: i == 0,
            aug_seed: i as u64,
        })
        .collect();
    // Warm up (page cache, allocator).
    load_frame(source.as_ref(), pipeline, &frames[0], true)?;
    let mut total = LoadTimes::default();
    let t0 = Instant::now();
    for f in &frames {
        let (_, t) = load_frame(source.as_ref(), pipeline, f, true)?;
        total.read += t.read;
        total.decode += t.decode;
        total.warp += t.warp;
    }
    let seq = t0.elapsed().as_secs_f64();
    let frames2 = frames.clone();
    let src2 = source.clone();
    let pipe2 = pipeline.clone();
    let mut i = 0usize;
    let mut pf = Prefetcher::spawn(4, move || {
        let f = frames2.get(i).copied()?;
        i += 1;
        Some(load_frame(src2.as_ref(), &pipe2, &f, true).map(|_| ()))
    });
    let t1 = Instant::now();
    let mut got = 0;
    while let Some(r) = pf.next() {
        r?;
        got += 1;
    }
    let pre = t1.elapsed().as_secs_f64();
    let images = source.samples()[0].cameras.len();
    Ok(LoaderBench {
        bench: "loader",
        samples: n,
        images_per_sample: images,
        samples_per_s: n as f64 / seq,
        prefetched_samples_per_s: got as f64 / pre,
        read_ms: total.read * 1e3 / n as f64,
        decode_ms: total.decode * 1e3 / n as f64,
        warp_ms: total.warp * 1e3 / n as f64,
        input: [
            pipeline.config().input_width,
            pipeline.config().input_height,
        ],
    })
}
