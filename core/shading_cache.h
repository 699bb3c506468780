// The §4.5 cache, light by light. The view-independent shading of a reference pixel (ambient +
// diffuse with shadows, ARCHITECTURE.md) needs each light's unshadowed irradiance there, which
// depends on the light and the pixel only — not on the view, the visibility or other lights.
// For an area light it is a sum over every sample, the dominant cost of rebuilding the cache, so
// it is kept per (reference, area light) and a change of one light recomputes only that light's
// map; the cache itself is re-summed from the maps with ShadeViewIndependent's arithmetic (the
// same bits as ComputeViewIndependentShading). Point-like lights (one sample) are evaluated on
// the fly: a map would cost 12 bytes per pixel to save a few multiplications.
#pragma once

#include <opencv2/core.hpp>
#include <span>

#include "core/lights.h"
#include "core/shade.h"
#include "core/view_source.h"

namespace relight {

// Whether a light's unshadowed irradiance is worth a map (more than one sample).
bool CachesIrradiance(const Light& light);

// UnshadowedIrradiance(light, pixel) for every foreground pixel of the source (rows in
// parallel); zero on background pixels and pixels without a normal (ambient only there).
cv::Mat3f UnshadowedIrradianceMap(const ViewSource& source, const Light& light);

// The §4.5 cache of a source (ambient + diffuse with shadows per pixel, zero on background),
// with the irradiance of lights[i] read from irradiance[i] where that is not null (a map of
// UnshadowedIrradianceMap for the same source and light) and computed otherwise: the same bits
// either way. ComputeViewIndependentShading (below) is this with no maps.
cv::Mat3f ViewIndependentShadingFromMaps(const ViewSource& source, std::span<const Light> lights,
                                         std::span<const cv::Mat3f* const> irradiance,
                                         const MaterialTable& materials);

// Ambient + diffuse with shadows for every reference pixel (the §4.5 cache, the paper's idea 2):
// recompute after a light change; zero for background pixels. Parallel over rows (TBB).
cv::Mat3f ComputeViewIndependentShading(const ViewSource& source, std::span<const Light> lights,
                                        const MaterialTable& materials);

}  // namespace relight
