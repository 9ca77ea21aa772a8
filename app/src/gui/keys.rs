//! egui's keys by the names the keyboard mapping gives them (`assets/devices/keyboard.toml`).

/// The mapping's name for `key`: egui's name, lower-cased (`w`, `space`, `up`, `enter`).
pub fn key_name(key: egui::Key) -> String {
    key.name().to_lowercase()
}

/// Whether some egui key has the mapping name `name`.
pub fn is_key_name(name: &str) -> bool {
    egui::Key::ALL.iter().any(|&k| key_name(k) == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_named_as_egui_names_them_lower_cased() {
        assert_eq!(key_name(egui::Key::ArrowUp), "up");
        assert_eq!(key_name(egui::Key::Space), "space");
        assert!(is_key_name("left") && is_key_name("w") && is_key_name("backspace"));
        assert!(!is_key_name("arrowup") && !is_key_name("spacebar"));
    }

    #[test]
    fn the_shipped_keyboard_mapping_names_only_real_keys() {
        let path = tandem_sim::assets::assets_dir().join("devices/keyboard.toml");
        let mapping = tandem_input::mapping::Mapping::load(&path).expect("it loads");
        let unknown: Vec<&str> = mapping.input_names().filter(|n| !is_key_name(n)).collect();
        assert_eq!(unknown, Vec::<&str>::new());
        assert!(
            mapping.input_names().count() >= 16,
            "every key of the map is checked"
        );
    }
}
