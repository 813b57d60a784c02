//! [`TreeBuilder`]: the 13 tables of a test tree as the reader's typed records, with the static
//! tables every tree shares and one writer.

use std::path::Path;

use momad_dataloader::classes::{ATTRIBUTES, CATEGORIES};
use momad_dataloader::nuscenes::tables::{
    Attribute, Category, Modality, Sensor, TableName, Tables, Visibility,
};

/// The visibility levels of nuScenes, tokens `"1"` … `"4"`.
const VISIBILITY_LEVELS: [&str; 4] = ["v0-40", "v40-60", "v60-80", "v80-100"];

/// A nuScenes tree being assembled: push records into [`TreeBuilder::tables`], then
/// [`TreeBuilder::write`].
#[derive(Debug, Clone)]
pub struct TreeBuilder {
    /// The records so far.
    pub tables: Tables,
}

impl Default for TreeBuilder {
    fn default() -> Self {
        Self::new()
    }
}

impl TreeBuilder {
    /// A tree with the static tables: the 23 categories and 8 attributes of nuScenes v1.0
    /// (tokens [`Self::category_token`], [`Self::attribute_token`]) and the 4 visibility levels.
    pub fn new() -> Self {
        let mut tables = Tables::default();
        tables.category = CATEGORIES
            .iter()
            .map(|c| Category {
                token: Self::category_token(c),
                name: (*c).to_string(),
                description: format!("fixture {c}"),
                index: None,
            })
            .collect();
        tables.attribute = ATTRIBUTES
            .iter()
            .map(|a| Attribute {
                token: Self::attribute_token(a),
                name: (*a).to_string(),
                description: (*a).to_string(),
            })
            .collect();
        tables.visibility = VISIBILITY_LEVELS
            .iter()
            .enumerate()
            .map(|(i, l)| Visibility {
                token: (i + 1).to_string(),
                level: (*l).to_string(),
                description: (*l).to_string(),
            })
            .collect();
        Self { tables }
    }

    /// The token of category `name`.
    pub fn category_token(name: &str) -> String {
        format!("cat-{name}")
    }

    /// The token of attribute `name`.
    pub fn attribute_token(name: &str) -> String {
        format!("attr-{name}")
    }

    /// The token of sensor `channel`.
    pub fn sensor_token(channel: &str) -> String {
        format!("sensor-{channel}")
    }

    /// Adds the sensor of `channel` and returns its token.
    pub fn add_sensor(&mut self, channel: &str, modality: Modality) -> String {
        let token = Self::sensor_token(channel);
        self.tables.sensor.push(Sensor {
            token: token.clone(),
            channel: channel.to_string(),
            modality,
        });
        token
    }

    /// Writes the 13 tables into `<root>/<version>/` (created).
    ///
    /// # Errors
    /// I/O errors of the folder or the files.
    pub fn write(&self, root: &Path, version: &str) -> std::io::Result<()> {
        std::fs::create_dir_all(root.join(version))?;
        let files = self
            .tables
            .to_json()
            .map_err(|(name, e)| std::io::Error::other(format!("{}: {e}", name.file_name())))?;
        for (name, bytes) in files {
            std::fs::write(TableName::path(name, root, version), bytes)?;
        }
        Ok(())
    }
}

/// The `(prev, next)` tokens of element `i` of a chain (empty strings at the ends).
pub fn chain_links(tokens: &[String], i: usize) -> (String, String) {
    let prev = if i > 0 {
        tokens[i - 1].clone()
    } else {
        String::new()
    };
    let next = tokens.get(i + 1).cloned().unwrap_or_default();
    (prev, next)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_tree_the_reader_loads_back() {
        let mut b = TreeBuilder::new();
        let lidar = b.add_sensor("LIDAR_TOP", Modality::Lidar);
        let dir = std::env::temp_dir().join(format!("momad-testkit-{}", std::process::id()));
        b.write(&dir, "v").unwrap();
        let back = Tables::read(&dir, "v").unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(back.category.len(), 23);
        assert_eq!(back.attribute.len(), 8);
        assert_eq!(back.visibility[3].token, "4");
        assert_eq!(back.sensor[0].token, lidar);
        assert_eq!(back.category, b.tables.category);
    }

    #[test]
    fn chain_links_are_empty_at_the_ends() {
        let t: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        assert_eq!(chain_links(&t, 0), (String::new(), "b".into()));
        assert_eq!(chain_links(&t, 1), ("a".into(), "c".into()));
        assert_eq!(chain_links(&t, 2), ("b".into(), String::new()));
    }
}
