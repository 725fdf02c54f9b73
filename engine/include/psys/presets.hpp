// Built-in scenes: the course framework's six, with its exact geometry and
// default parameters (docs/presets.md). One place builds them for the command line,
// the tests and the benchmarks.
#pragma once

#include <optional>
#include <span>
#include <string_view>

#include "psys/scene.hpp"

namespace psys {

struct PresetInfo {
  std::string_view name;
  std::string_view description;
  bool sized;  // takes a particle count (PresetOptions::n)
};
std::span<const PresetInfo> presets();

struct PresetOptions {
  std::optional<Index> n;  // about how many particles a sized preset has (default: its own)
};

// The preset called `name`, or nullopt if there is none. Throws
// std::invalid_argument if `options` do not fit it (a size for an unsized preset,
// a size out of range).
std::optional<Scene> make_preset(std::string_view name, const PresetOptions& options = {});

// jelly: a soft square block of side x side particles (side = round(sqrt(n)),
// at least 2) on a regular grid of spacing a = 0.8 / (side - 1) spanning
// [-0.4, 0.4] x [-0.4, 0.4], at rest, falling under gravity onto the floor of
// the box [-1, 1]^2 with force collisions. Springs: structural (horizontal,
// vertical) and shear (both diagonals of every cell); triangles: every cell split
// along its rising diagonal into two counter-clockwise triangles, area forces on.
// The material does not change with n: the block weighs 1 kg (mass 1/side^2 per
// particle, radius a/2); springs keep k_s = 1000 N/m (a 2D lattice's modulus does
// not depend on its spacing), k_A = k_s / a^2; viscous and spring damping scale
// with the particle mass so the damping rates (d/m = 1/s, k_d/m = 10/s) are the
// course's. Collision stiffness stays 1000 N/m per particle. The explicit
// stability limit shrinks like 1/side (symplectic Euler: about 6e-4 s at the
// default 1024, below the preset's h = 0.001); the implicit step is what it is
// for, and the scene recommends it (Scene::recommended_integrator).
Scene make_jelly(Index n);
inline constexpr Index kDefaultJellyParticles = 1024;

// gas: exactly n particles at rest on a jittered square lattice filling
// [-0.95, 0.95]^2 (spacing a = 1.9 / ceil(sqrt(n)), each point moved by up to a/4
// in x and y by a fixed pseudo-random sequence, the same on every machine), with
// the radius-limited repulsion on, no external force and force collisions with the
// box. R = sqrt(15 A / (pi n)), A = 1.9^2, so that each particle has about 15
// neighbours within R; C = 1 N, mass 0.1 kg, radius min(0.03, a/4) m, viscous
// damping 0.1 kg/s (the course's defaults): the particles push apart and settle
// into an even spread, as the report's 30, 100 and 250 did.
Scene make_gas(Index n);
inline constexpr Index kDefaultGasParticles = 1000;

// bodies: about n / 9 small soft octagons (the octagon preset's 9 particles, 16
// springs and 8 area triangles each, radius r) on a lattice filling the upper
// three quarters of the box, each turned by a random angle and thrown with a small
// random velocity, falling under gravity onto the floor and onto one another. The
// repulsion is what makes the bodies collide: R = 0.75 r, just short of the
// octagon's edge (0.765 r), so that a body does not push on itself while a
// particle of another body cannot slip between two of its neighbours.
// The material is the octagon's scaled to the body size: mass 0.1 (r / 0.2)^2 kg
// per particle (constant density); springs of natural frequency
// w = max(100, sqrt(rows g / (0.05 r))) rad/s, rows the lattice's rows of bodies
// (the bottom body sags by ~5% under the pile), k_s = m w^2, k_d = 0.1 sqrt(k_s m) (the course's 5% damping ratio),
// k_A = 4 k_s / r^2 (the octagon's k_A r^2 / k_s), walls as stiff as springs.
// Viscous damping d / m = 5/s (a thick medium: bodies land at under 2 m/s and do
// not punch through one another). C = max(k_s R, 50 rows m g: fifty times the
// weight of one particle per row of bodies), so that the bottom of the pile
// holds. dt = min(0.001, 0.25 / w,
// 0.5 / w_c), w_c = sqrt(16 C / (R m)) the stiffest contact (a pair pressed to
// R / 4): 3.8e-4 s at the default 100 bodies, smaller for larger n (deeper piles
// need stiffer contacts).
Scene make_bodies(Index n);
inline constexpr Index kDefaultBodiesParticles = 900;
// Sized presets refuse more particles than this (about 2 GB of scene and scratch).
inline constexpr Index kMaxPresetParticles = 20'000'000;

// The elements a sized preset has at size n (make_jelly, make_gas, make_bodies),
// counted without building it, so that what a size would cost can be checked
// first; nullopt for a name that is not a sized preset. n in [4,
// kMaxPresetParticles], the sizes make_preset takes (the counts of larger ones
// do not fit an Index).
struct PresetSize {
  Index particles = 0, springs = 0, triangles = 0;
};
std::optional<PresetSize> sized_preset_size(std::string_view name, Index n);

}  // namespace psys
