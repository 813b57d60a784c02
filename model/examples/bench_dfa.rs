use burn::prelude::*;
use momad_model::{bench_aggregation, AggregationHead, ModelConfig, Preset};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let preset = if args.get(1).map(|s| s.as_str()) == Some("paper") { Preset::Paper } else { Preset::Tiny };
    let head = if args.get(2).map(|s| s.as_str()) == Some("map") { AggregationHead::Map } else { AggregationHead::Det };
    let dense = args.iter().any(|a| a == "--dense");
    let r = bench_aggregation(&ModelConfig::preset(preset), head, 3, dense, &Device::flex());
    println!("{r:#?}");
}
