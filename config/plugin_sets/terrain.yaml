# Plugin sets of the terrain role. Stages run in the order listed: point filters, then the (single) fusion
# stage, then map updaters. A stage reads its local `params` first, then `terrain/<section>/<key>`.
plugin_sets:
  terrain_default:
    roi_crop: {import: "services.terrain.plugins:RoiCrop"}
    voxel_filter: {import: "services.terrain.plugins:VoxelGridFilter"}
    outlier_filter: {import: "services.terrain.plugins:GridOutlierFilter"}
    support_filter: {import: "services.terrain.plugins:SurfaceSupportFilter"}
    veil_filter: {import: "services.terrain.plugins:VeilFilter"}
    fusion: {import: "services.terrain.plugins:TopSurfaceFusion"}
    normals: {import: "services.terrain.plugins:PlaneFitNormals"}
  terrain_no_outlier:               # no artefact filtering at all: for clean simulated sensors only
    roi_crop: {import: "services.terrain.plugins:RoiCrop"}
    voxel_filter: {import: "services.terrain.plugins:VoxelGridFilter"}
    fusion: {import: "services.terrain.plugins:TopSurfaceFusion"}
    normals: {import: "services.terrain.plugins:PlaneFitNormals"}
  terrain_open3d:                  # open3d's statistical outlier removal instead of the grid filter
    roi_crop: {import: "services.terrain.plugins:RoiCrop"}
    voxel_filter: {import: "services.terrain.plugins:VoxelGridFilter"}
    statistical_outlier: {import: "services.terrain.plugins:StatisticalOutlierFilter", params: {neighbors: 20, std_ratio: 2.0}}
    support_filter: {import: "services.terrain.plugins:SurfaceSupportFilter"}
    veil_filter: {import: "services.terrain.plugins:VeilFilter"}
    fusion: {import: "services.terrain.plugins:TopSurfaceFusion"}
    normals: {import: "services.terrain.plugins:PlaneFitNormals"}
