//! Heap storage for the core's filter: the core allocates nothing, so the std side owns every
//! buffer, sized exactly by [`SlamConfig::buffer_sizes`].

use contextslam_core::ancestry::AncestryNode;
use contextslam_core::config::{BufferSizes, ConfigError};
use contextslam_core::context_map::{InternedText, Landmark};
use contextslam_core::context_slam::Particle;
use contextslam_core::scan_matcher::MatchPoint;
use contextslam_core::tile_arena::{Tile, TileRef};
use contextslam_core::{FilterBuffers, SlamConfig};
use std::mem::size_of;

/// Every buffer of one filter.
pub struct FilterMemory {
    sizes: BufferSizes,
    particles_n: usize,
    tiles: Vec<Tile>,
    tile_refcounts: Vec<u32>,
    tile_free_list: Vec<u32>,
    tile_tables: Vec<TileRef>,
    particles: Vec<Particle>,
    log_weights: Vec<f32>,
    weights: Vec<f32>,
    resample_indices: Vec<u16>,
    landmarks: Vec<Landmark>,
    texts: Vec<InternedText>,
    trajectory_nodes: Vec<AncestryNode>,
    trajectory_free_list: Vec<u32>,
    match_points: Vec<MatchPoint>,
}

impl FilterMemory {
    /// Allocates the buffers of `config`. Large zero-filled buffers (tiles, counts, free
    /// lists) come from the allocator's zeroed pages, so memory the filter never touches is
    /// never made resident.
    pub fn for_config(config: &SlamConfig) -> Result<Self, ConfigError> {
        let s = config.buffer_sizes()?;
        let n = usize::from(config.particles);
        Ok(FilterMemory {
            sizes: s,
            particles_n: n,
            // Not `vec![[0; TILE_CELLS]; n]`: that clones the array into every slot, making the
            // whole reserve resident; zeroed pages stay unmapped until a tile is used.
            tiles: bytemuck::allocation::zeroed_vec(s.tiles),
            tile_refcounts: vec![0; s.tiles],
            tile_free_list: vec![0; s.tiles],
            tile_tables: vec![TileRef::NONE; s.particle_slots * s.tiles_per_map],
            particles: vec![Particle::default(); s.particle_slots],
            log_weights: vec![0.0; n],
            weights: vec![0.0; n],
            resample_indices: vec![0; n],
            landmarks: vec![Landmark::default(); s.landmarks],
            texts: vec![InternedText::default(); s.texts],
            trajectory_nodes: vec![AncestryNode::default(); s.trajectory_nodes],
            trajectory_free_list: vec![0; s.trajectory_nodes],
            match_points: vec![MatchPoint::default(); s.beams],
        })
    }

    /// The buffers, borrowed by a filter.
    pub fn buffers(&mut self) -> FilterBuffers<'_> {
        FilterBuffers {
            tiles: &mut self.tiles,
            tile_refcounts: &mut self.tile_refcounts,
            tile_free_list: &mut self.tile_free_list,
            tile_tables: &mut self.tile_tables,
            particles: &mut self.particles,
            log_weights: &mut self.log_weights,
            weights: &mut self.weights,
            resample_indices: &mut self.resample_indices,
            landmarks: &mut self.landmarks,
            texts: &mut self.texts,
            trajectory_nodes: &mut self.trajectory_nodes,
            trajectory_free_list: &mut self.trajectory_free_list,
            match_points: &mut self.match_points,
        }
    }

    /// Bytes reserved for the filter: the whole of its memory, fixed at start.
    #[must_use]
    pub fn reserved_bytes(&self) -> usize {
        let s = &self.sizes;
        let n = self.particles_n;
        s.tiles * (size_of::<Tile>() + 2 * size_of::<u32>())
            + s.particle_slots * s.tiles_per_map * size_of::<TileRef>()
            + s.particle_slots * size_of::<Particle>()
            + n * (2 * size_of::<f32>() + size_of::<u16>())
            + s.landmarks * size_of::<Landmark>()
            + s.texts * size_of::<InternedText>()
            + s.trajectory_nodes * (size_of::<AncestryNode>() + size_of::<u32>())
            + s.beams * size_of::<MatchPoint>()
    }

    /// Bytes of the filter's memory in use, given the tiles and trajectory nodes in use: the
    /// fixed buffers plus the used part of the two pools.
    #[must_use]
    pub fn used_bytes(&self, tiles: usize, trajectory_nodes: usize) -> usize {
        let s = &self.sizes;
        self.reserved_bytes()
            - (s.tiles - tiles.min(s.tiles)) * (size_of::<Tile>() + 2 * size_of::<u32>())
            - (s.trajectory_nodes - trajectory_nodes.min(s.trajectory_nodes))
                * (size_of::<AncestryNode>() + size_of::<u32>())
    }
}
