// The colours of a drawn scene, one set for the PNG frames (cli/render.cpp) and
// the viewer (viewer/gl_renderer.cpp), so that both show a scene the same way.
#pragma once

namespace psys::cli::palette {

struct Rgb {
  double r, g, b;
};
inline constexpr Rgb kBackground{1.0, 1.0, 1.0};
inline constexpr Rgb kWallFill{0.93, 0.93, 0.94};  // the side of a plane no particle may enter
inline constexpr Rgb kWallHatch{0.62, 0.62, 0.66};
inline constexpr Rgb kWallLine{0.25, 0.25, 0.28};
inline constexpr Rgb kSpring{0.55, 0.55, 0.55};
inline constexpr Rgb kParticle{0.10, 0.50, 0.45};  // teal: apart from the strain's blue and red
inline constexpr Rgb kParticleEdge{0.04, 0.30, 0.27};
inline constexpr Rgb kLocked{0.30, 0.30, 0.34};
inline constexpr Rgb kLockedEdge{0.0, 0.0, 0.0};
inline constexpr Rgb kDrag{0.95, 0.45, 0.0};
inline constexpr Rgb kForce{0.50, 0.12, 0.75};
inline constexpr Rgb kCompressed{0.20, 0.40, 0.95};  // a triangle at A/A0 - 1 = -kStrainFull and below
inline constexpr Rgb kStretched{0.92, 0.18, 0.12};   // at +kStrainFull and above
inline constexpr Rgb kCaption{0.08, 0.08, 0.08};

// |A/A0 - 1| at which a triangle has the full colour; white at rest.
inline constexpr double kStrainFull = 0.3;
// At most one force arrow per this many image pixels (every k-th particle beyond).
inline constexpr int kPixelsPerArrow = 256;

}  // namespace psys::cli::palette
