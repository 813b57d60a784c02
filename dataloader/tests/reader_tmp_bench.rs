use momad_dataloader::nuscenes::tables::SampleData;
#[test]
fn bench() {
    let p = std::path::Path::new("/tmp/bigtab/v1.0-trainval/sample_data.json");
    let t = std::time::Instant::now();
    let bytes = std::fs::read(p).unwrap();
    let sd: Vec<SampleData> = serde_json::from_slice(&bytes).unwrap();
    println!("BENCH from_slice {} rows {:?}", sd.len(), t.elapsed());
}
