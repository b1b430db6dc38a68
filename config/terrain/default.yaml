# The terrain service's default parameters (role `terrain`); its plugin sets are in config/plugin_sets/terrain.yaml.
# A parameter set of the terrain role (config/params/terrain.yaml) is merged over these.
parameter_set:
  name: terrain_default
  plugin_set: terrain_default
  terrain:
    resolution: 0.02            # m per cell
    tile_size: 64               # cells per tile side in updates
    max_points: 2000000         # larger scans are rejected (the map stays unchanged)
    queue_size: 4               # scans waiting to be fused; under overload the oldest are dropped
    heartbeat: 1.0              # s between version heartbeats on terrain/update
    save_period: 2.0            # s between saves of the durable map (STATE_DIR/map.fmap) while it changes
    resume_window: 60.0         # s: a restart within this of the last save (a supervisor's restart) continues
                                #   the map; a later, cold start begins empty and keeps the old one as maps/previous
    map:
      mode: rolling             # rolling: a robot-centred window that moves with the sensor (grid_map's move());
                                #   fixed: the world window x_range x y_range
      size: [12.0, 12.0]        # m (x, y) of the rolling window; it moves in whole tiles (tile_size cells), so
                                #   tile boundaries stay fixed in the world; cells that leave are dropped
      recenter: 1.0             # m the sensor may stray from the window's centre (per axis) before it re-centres
                                #   (at least half a tile); a scan with points near the sensor outside it moves it too
      x_range: [-4.0, 12.0]     # m, world frame (fixed mode)
      y_range: [-6.0, 6.0]
    roi:                        # region of interest: an ellipse ahead of the sensor when its heading is known
      radius: 4.5               # m, forward semi-axis (the circle's radius when the heading is unknown)
      lateral: 3.0              # m, sideways semi-axis
      forward_offset: 1.5       # m from the sensor to the ellipse centre along the heading
      z_min: -3.0               # m relative to the sensor origin
      z_max: -0.2
      max_range: 8.0
      min_range: 0.6            # m; nearer returns are dust or the robot itself
    voxel:
      leaf_z: 0.02              # m; xy leaf = the map cell
    outlier:
      cell_size: 0.06           # m, coarse occupancy cell
      min_neighbors: 3          # other points needed in the 3x3x3 neighbourhood
    support:                    # a cell's top needs neighbours at its height (drops dust and spikes)
      radius: 0.04              # m around the cell
      dz: 0.04                  # m of height difference that still confirms
      min_support: 2            # confirming cells (or the cell's own mapped height)
      wall_band: 0.05           # m; a cell whose points run 2 bands below its top, with under
      wall_fraction: 0.35       #   this share of their weight in the top band, holds a wall face: dropped,
                                #   unless its top reaches wall_cut (default roi z_max): a wall taller than the view
    veil:                       # mixed pixels behind depth discontinuities, returns from behind a surface
      jump: 0.02                # m an occluding surface must stand above the point
      eps: 0.02                 # m of ray clearance above that surface that still counts as grazing it
      footprint: 0.005          # rad one return averages over (beam divergence), unless the scan says
      max_walk: 1.5             # m searched back along the ray
    fusion:
      band: 0.05                # m below a cell's top point that still counts as its top surface
      sensor_sigma: 0.01        # m, range noise assumed per point
      gate_sigma: 3.0
      gate_abs: 0.03            # m
      min_variance: 4.0e-6      # m^2, keeps old cells adapting
      clear_after: 3            # consecutive lower scans before a cell may go down
      confirm_weight: 3         # points a higher surface needs to replace a known cell at once (else: next scan)
      confirm_new: 1            # the same for a cell not known yet (1: the support filter vouches for it)
      normal_trigger: 0.002     # m a cell must move before the normals around it are refitted
    normals:
      radius: 0.07              # m, half the foot width: plane fit over (2k+1)^2 cells
      min_cells: 6
      edge_band: 0.04           # m; at a step edge only cells this close to the cell's own height are fitted
      edge_rms: 0.01            # m of plane-fit residual that marks a step edge in the window
      # Windows around each cell compete: the facet a cell is on fits best, so crests and toes keep their slopes
      noise: 0.002              # m of height noise per cell assumed at least when telling a kink from noise
      min_spread: 0.25          # a window must pin the slope this well (share of a full window's n * spread) or is too sparse
      kink: 1.5                 # a window leaving more than this times the least residual (rms) around holds a kink: out
      agree: 2.0                # windows scoring within this factor of the best are averaged
