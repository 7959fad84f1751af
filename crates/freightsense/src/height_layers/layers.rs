//! Layers from heights, and the load they make.

/// How layers are told apart: at or above `threshold_m` an object is on the
/// second layer, each further `layer_height_m` one layer up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LayerParams {
    /// Height of one layer (a basket), metres.
    pub layer_height_m: f64,
    /// Height from which an object is on the second layer, metres.
    pub threshold_m: f64,
}

impl Default for LayerParams {
    fn default() -> Self {
        LayerParams { layer_height_m: 0.26, threshold_m: 0.30 }
    }
}

impl LayerParams {
    /// The layer, counted from 1, of an object whose top is at `height_m`.
    pub fn layer_of(&self, height_m: f64) -> u32 {
        if height_m < self.threshold_m {
            1
        } else {
            // Saturating: a height past any stack is the top layer the counts keep.
            let above = ((height_m - self.threshold_m) / self.layer_height_m).floor();
            (2.0 + above).min(MAX_LAYERS as f64) as u32
        }
    }
}

impl LayerParams {
    /// True when a height `height_m` ± two `sigma_m` stays on one layer.
    pub fn is_sure(&self, height_m: f64, sigma_m: f64) -> bool {
        let (lo, hi) = (height_m - 2.0 * sigma_m, height_m + 2.0 * sigma_m);
        self.layer_of(lo) == self.layer_of(hi)
    }
}

/// The most layers counted: no stack on a transporter is higher.
pub const MAX_LAYERS: u32 = 64;

/// What a detection's class means for the load.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cargo {
    /// An empty basket.
    Empty,
    /// A full basket.
    Full,
    /// Loose fruit: a known class that is not a basket.
    Loose,
    /// A class this project does not know: kept, not counted.
    Unknown,
}

impl Cargo {
    /// The paper's classes: `basket`, `fullbasket`, `orange`.
    pub fn of_class(class: &str) -> Cargo {
        match class {
            "basket" => Cargo::Empty,
            "fullbasket" => Cargo::Full,
            "orange" => Cargo::Loose,
            _ => Cargo::Unknown,
        }
    }

    /// True for a basket, empty or full.
    pub fn is_basket(self) -> bool {
        matches!(self, Cargo::Empty | Cargo::Full)
    }
}

/// Baskets per layer, lowest first.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LayerCounts {
    /// Baskets on each layer, hidden ones included.
    pub baskets: Vec<u32>,
    /// Full baskets on each layer.
    pub full: Vec<u32>,
}

impl LayerCounts {
    /// The load that a frame's baskets imply: each basket seen on layer `l`
    /// stands on `l − 1` baskets the camera cannot see, and those count as
    /// full (a basket is stacked only on a filled one).
    pub fn from_seen(seen: impl IntoIterator<Item = (Cargo, u32)>) -> LayerCounts {
        let mut c = LayerCounts::default();
        for (cargo, layer) in seen {
            if !cargo.is_basket() || layer == 0 || layer > MAX_LAYERS {
                continue;
            }
            let l = layer as usize;
            if c.baskets.len() < l {
                c.baskets.resize(l, 0);
                c.full.resize(l, 0);
            }
            for below in 0..l - 1 {
                c.baskets[below] += 1;
                c.full[below] += 1;
            }
            c.baskets[l - 1] += 1;
            c.full[l - 1] += (cargo == Cargo::Full) as u32;
        }
        c
    }

    /// Keeps, layer by layer, the larger count: a loading run only adds
    /// baskets, so a count that drops means the layer is hidden, not emptied.
    pub fn keep_max(&mut self, frame: &LayerCounts) {
        if self.baskets.len() < frame.baskets.len() {
            self.baskets.resize(frame.baskets.len(), 0);
            self.full.resize(frame.baskets.len(), 0);
        }
        for (l, (&b, &f)) in frame.baskets.iter().zip(&frame.full).enumerate() {
            self.baskets[l] = self.baskets[l].max(b);
            self.full[l] = self.full[l].max(f);
        }
    }

    /// Baskets and full baskets per layer up to the highest layer in use
    /// (at least one), the two of the same length.
    pub fn per_layer(&self) -> (Vec<u32>, Vec<u32>) {
        let n = self.baskets.iter().rposition(|&b| b > 0).map_or(1, |i| i + 1);
        let take = |v: &[u32]| (0..n).map(|i| v.get(i).copied().unwrap_or(0)).collect();
        (take(&self.baskets), take(&self.full))
    }

    /// Full baskets × `basket_volume_m3`.
    pub fn volume_m3(&self, basket_volume_m3: f64) -> f64 {
        self.full.iter().sum::<u32>() as f64 * basket_volume_m3
    }

    /// Layers, from the bottom, that hold at least `per_layer` full baskets
    /// (and at least one).
    pub fn layers_full(&self, per_layer: u32) -> u32 {
        self.full.iter().take_while(|&&f| f >= per_layer.max(1)).count() as u32
    }
}

/// What a loading run's totals are measured against: the transporter's
/// layout (it is also what a shard hands on, with its counts, to the next).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Load {
    /// Baskets a full layer holds.
    pub per_layer: u32,
    /// Layers the transporter takes.
    pub capacity_layers: u32,
    /// One basket's volume, m³.
    pub basket_volume_m3: f64,
}

/// The run's load as one frame reports it: the counts so far, and what they make.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RunTotals {
    /// Baskets on each layer so far, lowest first (hidden ones included).
    pub baskets_per_layer: Vec<u32>,
    /// Full baskets on each layer so far.
    pub full_baskets_per_layer: Vec<u32>,
    /// Baskets counted that this frame does not show.
    pub hidden_baskets: u32,
    /// Full baskets × a basket's volume, m³.
    pub load_volume_m3: f64,
    /// Layers from the bottom holding `per_layer` full baskets.
    pub layers_full: u32,
    /// Whether `layers_full` reached the capacity.
    pub at_capacity: bool,
}

impl RunTotals {
    /// The totals of `counts` for a frame that shows `seen_baskets` baskets itself.
    pub fn of(counts: &LayerCounts, seen_baskets: u32, load: &Load) -> RunTotals {
        let (baskets_per_layer, full_baskets_per_layer) = counts.per_layer();
        let layers_full = counts.layers_full(load.per_layer);
        RunTotals {
            baskets_per_layer,
            full_baskets_per_layer,
            hidden_baskets: counts.baskets.iter().sum::<u32>().saturating_sub(seen_baskets),
            load_volume_m3: counts.volume_m3(load.basket_volume_m3),
            layers_full,
            at_capacity: layers_full >= load.capacity_layers,
        }
    }
}
