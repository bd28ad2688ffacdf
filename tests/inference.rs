//! The real ONNX Runtime on models we build: the contract is checked on load, and a
//! frame's keypoints come out where the model's weights put them.

use std::path::Path;

use eventpoint::SensorSize;
use eventpoint::encode::GrayFrame;
use eventpoint::features::{DetectorParams, Interpolation, MatchParams, detect, match_descriptors, sample_descriptors};
use eventpoint::infer::onnx::{Dim, OnnxGraph};
use eventpoint::infer::{Model, ModelError, SessionOptions, probe};

fn frame_with(sensor: SensorSize, lit: &[(usize, usize)]) -> GrayFrame {
    let mut f = GrayFrame::zeros(sensor);
    for &(x, y) in lit {
        f.data[y * f.width + x] = 1.0;
    }
    f
}

#[test]
fn the_probe_finds_its_pixels_and_descriptors_match_across_a_shift() {
    let bytes = probe::corner_probe(16, 10_000);
    let mut model =
        Model::from_bytes(&bytes, Path::new("probe.onnx"), SessionOptions { intra_threads: 1, ..Default::default() })
            .unwrap();
    assert_eq!(model.info().window_us, Some(10_000));
    assert_eq!(model.info().descriptor_dim, Some(16));
    let lit = [(13, 21), (60, 29), (100, 62), (33, 50)];
    // 124x84 is cropped to 120x80.
    let out = model.run(&frame_with(SensorSize::new(124, 84), &lit)).unwrap();
    assert_eq!(out.semi.dim(), (65, 10, 15));
    let kps = detect(out.semi.view(), &DetectorParams::default());
    let mut found: Vec<(usize, usize)> = kps.iter().map(|k| (k.x as usize, k.y as usize)).collect();
    found.sort();
    let mut want = lit.to_vec();
    want.sort();
    assert_eq!(found, want);
    // The same pattern moved by one cell: each keypoint matches its counterpart.
    let shifted: Vec<(usize, usize)> = lit.iter().map(|&(x, y)| (x + 8, y + 8)).collect();
    let out2 = model.run(&frame_with(SensorSize::new(124, 84), &shifted)).unwrap();
    let kps2 = detect(out2.semi.view(), &DetectorParams::default());
    let d1 = sample_descriptors(out.desc.view(), &kps, Interpolation::Bicubic);
    let d2 = sample_descriptors(out2.desc.view(), &kps2, Interpolation::Bicubic);
    let matches = match_descriptors(d1.view(), d2.view(), &MatchParams::default());
    assert_eq!(matches.len(), 4);
    for m in matches {
        assert_eq!((kps[m.i].x + 8.0, kps[m.i].y + 8.0), (kps2[m.j].x, kps2[m.j].y));
        assert!(m.similarity > 0.999);
    }
}

#[test]
fn models_that_break_the_contract_are_refused_with_the_reason() {
    let opts = SessionOptions { intra_threads: 1, ..Default::default() };
    let dynamic = |n: &str| Dim::Dynamic(n.into());
    // An identity graph whose input is misnamed.
    let mut g = OnnxGraph::new();
    g.input("x", vec![dynamic("n"), Dim::Fixed(1), dynamic("h"), dynamic("w")])
        .output("semi", vec![dynamic("n"), Dim::Fixed(1), dynamic("h"), dynamic("w")])
        .node("Identity", &["x"], &["semi"], vec![]);
    let e = Model::from_bytes(&g.to_bytes(), Path::new("misnamed.onnx"), opts).err().unwrap();
    assert!(matches!(&e, ModelError::Contract { .. }) && e.to_string().contains("one input named `image`"), "{e}");
    // Right input, no `desc`.
    let mut g = OnnxGraph::new();
    g.input("image", vec![dynamic("n"), Dim::Fixed(1), dynamic("h"), dynamic("w")])
        .output("semi", vec![dynamic("n"), Dim::Fixed(1), dynamic("h"), dynamic("w")])
        .node("Identity", &["image"], &["semi"], vec![]);
    let e = Model::from_bytes(&g.to_bytes(), Path::new("half.onnx"), opts).err().unwrap();
    assert!(e.to_string().contains("no output `desc`"), "{e}");
    // A valid graph that declares a representation we make (fed it), and one we do not.
    let declaring = |representation: &[u8; 12]| {
        let mut bytes = probe::corner_probe(8, 10_000);
        let needle = b"tencode-gray";
        let at = bytes.windows(needle.len()).position(|w| w == needle).unwrap();
        bytes[at..at + needle.len()].copy_from_slice(representation);
        bytes
    };
    let surface = Model::from_bytes(&declaring(b"time-surface"), Path::new("ts.onnx"), opts).unwrap();
    assert_eq!(surface.info().input, eventpoint::encode::NetworkInput::TimeSurface);
    let e = Model::from_bytes(&declaring(b"voxel-grid-5"), Path::new("vg.onnx"), opts).err().unwrap();
    assert!(e.to_string().contains("expects `voxel-grid-5` frames") && e.to_string().contains("time-window"), "{e}");
    // Not a model at all, and no file.
    let e = Model::from_bytes(b"not onnx", Path::new("junk.onnx"), opts).err().unwrap();
    assert!(matches!(e, ModelError::Load { .. }) && e.to_string().contains("junk.onnx"), "{e}");
    let e = Model::load(Path::new("/nonexistent/model.onnx"), opts).err().unwrap();
    assert!(e.to_string().contains("no such file"), "{e}");
}

#[test]
fn frames_smaller_than_a_cell_are_refused() {
    let mut model =
        Model::from_bytes(&probe::corner_probe(8, 10_000), Path::new("p.onnx"), SessionOptions::default()).unwrap();
    let e = model.run(&GrayFrame::zeros(SensorSize::new(7, 40))).err().unwrap();
    assert!(matches!(e, ModelError::Frame { width: 7, .. }), "{e}");
}

#[test]
fn the_paper_architecture_runs_with_unit_descriptors() {
    use eventpoint::infer::architecture::Architecture;
    let lite = Architecture::table1(0.25, 64);
    let bytes = lite.random_onnx(1, 10_000);
    let mut model = Model::from_bytes(&bytes, Path::new("lite.onnx"), SessionOptions::default()).unwrap();
    assert_eq!(model.info().descriptor_dim, Some(64));
    let mut frame = GrayFrame::zeros(SensorSize::new(64, 48));
    frame.data.iter_mut().enumerate().for_each(|(i, v)| *v = ((i * 7919) % 13) as f32 / 13.0);
    let out = model.run(&frame).unwrap();
    assert_eq!((out.semi.dim(), out.desc.dim()), ((65, 6, 8), (64, 6, 8)));
    for i in 0..6 {
        for j in 0..8 {
            let n: f32 = (0..64).map(|k| out.desc[[k, i, j]].powi(2)).sum();
            assert!((n - 1.0).abs() < 1e-4, "cell ({i}, {j}) norm² {n}");
        }
    }
    assert_eq!(Architecture::PAPER.parameter_count(), 1_300_865);
}

/// Both shipped models read back into this project's architecture (the default with the
/// strided stem, its teacher with Table 1's), and written again from the weights read,
/// give the shipped files' outputs exactly: the reader, the writer and the models agree.
#[test]
fn the_shipped_models_read_back_as_their_architectures() {
    use eventpoint::infer::architecture::{Architecture, Stem};
    use eventpoint::infer::onnx::read_float_initializers;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut frame = GrayFrame::zeros(SensorSize::new(96, 64));
    frame.data.iter_mut().enumerate().for_each(|(i, v)| *v = if (i * 7919) % 17 < 2 { 0.8 } else { 0.0 });
    let options = || SessionOptions { intra_threads: 1, ..Default::default() };
    for (file, stem) in
        [("models/eventpoint.onnx", Stem::Strided), ("models/eventpoint-table1.onnx", Stem::FullResolution)]
    {
        let bytes = std::fs::read(root.join(file)).unwrap();
        let (arch, weights) = Architecture::from_initializers(&read_float_initializers(&bytes).unwrap()).unwrap();
        assert_eq!(arch, Architecture { stem, ..Architecture::table1(0.25, 128) }, "{file}");
        let values: usize = weights.iter().map(|(w, b)| w.len() + b.len()).sum();
        assert_eq!(values, arch.parameter_count(), "{file}");
        let shipped = Model::from_bytes(&bytes, Path::new(file), options()).unwrap().run(&frame).unwrap();
        let rewritten = arch.onnx(&weights, 10_000);
        let again = Model::from_bytes(&rewritten, Path::new("rewritten.onnx"), options()).unwrap().run(&frame).unwrap();
        assert_eq!((shipped.semi, shipped.desc), (again.semi, again.desc), "{file}");
    }
}

/// Match refinement on the frames' patches, with the shipped model on simulated planar
/// scenes (exact ground truth): the homographies come out nearer the truth than from the
/// keypoints alone, and more matches land within 3 px.
#[test]
fn refinement_brings_the_shipped_models_homographies_nearer_the_truth() {
    use eventpoint::eval::planar::{Method, PlanarProtocol, evaluate};
    use eventpoint::features::pair::PairParams;
    use eventpoint::sim::{Procedural, SceneConfig, TextureSource};

    let (mut model, _) = Model::load_or_shipped(None, SessionOptions::default()).unwrap();
    let scene = SceneConfig { texture: TextureSource::Procedural(Procedural::Polygons), ..SceneConfig::default() };
    let protocol = PlanarProtocol::paper(scene, 2);
    let refined = PairParams::for_model(model.info());
    let plain = PairParams { refine: None, ..refined };
    let mut run = |params: &PairParams| evaluate(&mut Method::Model(&mut model), &protocol, params).unwrap().gaps;
    let (with, without) = (run(&refined), run(&plain));
    let mean = |gaps: &[eventpoint::eval::planar::GapSummary],
                f: fn(&eventpoint::eval::planar::GapSummary) -> Option<f64>| {
        gaps.iter().filter_map(f).sum::<f64>() / gaps.len() as f64
    };
    let (corner_with, corner_without) = (mean(&with, |g| g.corner_error_px), mean(&without, |g| g.corner_error_px));
    assert!(corner_with < 0.9 * corner_without, "corner error {corner_with:.2} px refined vs {corner_without:.2} px");
    let (precision_with, precision_without) =
        (mean(&with, |g| g.match_precision), mean(&without, |g| g.match_precision));
    assert!(precision_with > precision_without, "precision {precision_with:.3} refined vs {precision_without:.3}");
}
