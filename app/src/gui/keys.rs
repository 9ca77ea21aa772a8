//! egui's keys by the names the keyboard mapping gives them (`assets/devices/keyboard.toml`),
//! and a check that a mapping only names keys that exist, so a typo is a notice rather than a
//! key that silently does nothing.

use tandem_input::mapping::Mapping;

/// The mapping's name for `key`: egui's name, lower-cased (`w`, `space`, `up`, `enter`).
pub fn key_name(key: egui::Key) -> String {
    key.name().to_lowercase()
}

/// The key names in `mapping` (an axis `a/b` names two) that no egui key has.
pub fn unknown_keys(mapping: &Mapping) -> Vec<String> {
    let axes = mapping.axes.iter().flat_map(|a| a.axis.split('/'));
    let buttons = mapping.buttons.iter().map(|b| b.button.as_str());
    axes.chain(buttons)
        .filter(|name| !egui::Key::ALL.iter().any(|&k| key_name(k) == *name))
        .map(str::to_string)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_sim::assets::assets_dir;

    #[test]
    fn the_shipped_keyboard_mapping_names_only_real_keys() {
        let path = assets_dir().join("devices/keyboard.toml");
        let mapping = Mapping::load(&path).expect("the shipped keyboard mapping loads");
        assert!(!mapping.axes.is_empty() && !mapping.buttons.is_empty());
        assert_eq!(unknown_keys(&mapping), Vec::<String>::new());
    }

    #[test]
    fn a_misspelt_key_is_reported() {
        let path = assets_dir().join("devices/keyboard.toml");
        let mut mapping = Mapping::load(&path).expect("the shipped keyboard mapping loads");
        mapping.axes[0].axis = "w/arrowdown".into();
        mapping.buttons[0].button = "spacebar".into();
        assert_eq!(unknown_keys(&mapping), ["arrowdown", "spacebar"]);
    }
}
