# Parameter sets of the terrain role (activate with: footstep params activate NAME --role terrain).
# They are merged over the terrain service's defaults in config/terrain/default.yaml.
parameter_sets:
  terrain:
    plugin_set: terrain_default
  terrain_no_outlier:
    plugin_set: terrain_no_outlier
  terrain_coarse:
    plugin_set: terrain_default
    terrain:
      resolution: 0.04
  terrain_open3d:
    plugin_set: terrain_open3d
