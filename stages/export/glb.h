// The GLB/b3dm container code moved to stages/gltf/glb.h (shared by export, ingest and check).
#pragma once

#include "stages/gltf/glb.h"
