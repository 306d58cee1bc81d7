//! The glTF reader on arbitrary bytes (`.gltf` JSON or `.glb`): it must return an error or a character,
//! never panic; when it loads, every animation's first frame is evaluated too.
#![no_main]

use libfuzzer_sys::fuzz_target;
use strainmatch::gltf::{Asset, Character};

fuzz_target!(|data: &[u8]| {
    if let Ok(asset) = Asset::from_bytes(data, None, "fuzz.gltf") {
        for name in asset.animation_names() {
            if let Ok(c) = Character::from_asset(&asset, Some(&name)) {
                let mut out = Vec::new();
                c.positions_at(0.0, &mut out);
            }
        }
    }
    let _ = strainmatch::gltf::write::read_labelled(data, "fuzz.glb");
});
