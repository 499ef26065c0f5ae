//! The semantic classes of an orchard scan, with the ids and colours used in files and pictures.

use serde::{Deserialize, Serialize};

/// What a point or segment is. The numeric ids are the `label` values in Pomona's PLY files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Class {
    /// Fruit.
    Apple = 0,
    /// Trunk, scaffold branches and twigs.
    Branch = 1,
    /// Leaf blades.
    Leaf = 2,
    /// Anything else: ground, sky returns, flying pixels, outliers.
    Other = 3,
}

impl Class {
    /// The classes the classifier distinguishes, in id order.
    pub const TREE: [Class; 3] = [Class::Apple, Class::Branch, Class::Leaf];

    /// The class with this file id, if any.
    pub fn from_id(id: i32) -> Option<Class> {
        match id {
            0 => Some(Class::Apple),
            1 => Some(Class::Branch),
            2 => Some(Class::Leaf),
            3 => Some(Class::Other),
            _ => None,
        }
    }

    /// The id stored in files.
    pub fn id(self) -> i32 {
        self as i32
    }

    /// Lower-case name, as used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Class::Apple => "apple",
            Class::Branch => "branch",
            Class::Leaf => "leaf",
            Class::Other => "other",
        }
    }

    /// Display colour (u8 RGB): apple red, branch brown, leaf green, other grey.
    pub fn color(self) -> [u8; 3] {
        match self {
            Class::Apple => [220, 30, 30],
            Class::Branch => [130, 85, 40],
            Class::Leaf => [40, 170, 60],
            Class::Other => [150, 150, 150],
        }
    }
}
