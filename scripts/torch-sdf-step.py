#!/usr/bin/env python3
"""The surface stage's SDF training step (IGR) in PyTorch on the CPU: the reference our burn step is timed against.

Same network, batch and loss as src/recon/surface/{net,igr}.rs: positional encoding of 6 octaves (39 inputs),
4 x [Linear(., 128) + Softplus(beta=100)] + Linear(128, 1) with geometric initialization; per step 2048 surface
points with normals and 1024 space points (half near the surface, half uniform in [-1, 1]^3) drawn fresh from a
pool of 50,000 samples of a sphere of radius 0.8 (the bench's sphere in network units); loss
mean|f| + 1.0 mean||grad f - n|| + 0.1 mean(||grad f|| - 1)^2 with grad f by autograd (create_graph=True);
Adam at lr 5e-3 (eps 1e-5, burn's default). Prints one JSON line.

Usage: torch-sdf-step.py --threads N --steps S --warmup W [--no-ftz] [--seed K]
Exits 1 when a run of 10 steps or more ends with a loss no lower than it started with.
"""

import argparse
import json
import math
import sys
import time

import torch

FREQUENCIES = 6
ENCODED = 3 + 3 * 2 * FREQUENCIES
WIDTH = 128
HIDDEN_LAYERS = 4
BETA = 100.0
INIT_RADIUS = 0.5
POOL = 50_000
SHAPE_RADIUS = 0.8
SURFACE_BATCH = 2048
SPACE_BATCH = 1024
NEAR_SIGMA = 0.05
LEARNING_RATE = 5e-3
NORMAL_WEIGHT = 1.0
EIKONAL_WEIGHT = 0.1


def encode(u):
    """[u, then per octave k: sin(2^k u) of the 3 axes, cos(2^k u) of the 3 axes], as net.rs lays it out."""
    parts = [u]
    for k in range(FREQUENCIES):
        a = u * float(1 << k)
        parts += [torch.sin(a), torch.cos(a)]
    return torch.cat(parts, dim=1)


class SdfNet(torch.nn.Module):
    def __init__(self, generator):
        super().__init__()
        layers = []
        inputs = ENCODED
        for _ in range(HIDDEN_LAYERS):
            layers += [torch.nn.Linear(inputs, WIDTH), torch.nn.Softplus(beta=BETA)]
            inputs = WIDTH
        layers.append(torch.nn.Linear(WIDTH, 1))
        self.layers = torch.nn.Sequential(*layers)
        self._geometric_init(generator)

    @torch.no_grad()
    def _geometric_init(self, generator):
        # As net.rs: the network starts near |u| - INIT_RADIUS, the encoding's sines and cosines at zero weight.
        linears = [m for m in self.layers if isinstance(m, torch.nn.Linear)]
        for i, layer in enumerate(linears[:-1]):
            layer.weight.normal_(0.0, math.sqrt(2.0 / WIDTH), generator=generator)
            layer.bias.zero_()
            if i == 0:
                layer.weight[:, 3:] = 0.0
        out = linears[-1]
        out.weight.normal_(math.sqrt(math.pi / WIDTH), 1e-4, generator=generator)
        out.bias.fill_(-INIT_RADIUS)

    def forward(self, u):
        return self.layers(encode(u))


def surface_pool(generator):
    """Area-uniform points on the sphere with their analytic (outward) normals."""
    d = torch.randn(POOL, 3, generator=generator)
    normals = d / d.norm(dim=1, keepdim=True)
    return SHAPE_RADIUS * normals, normals


def batch(points, normals, generator):
    """Surface points first (with normals), then near and uniform space points, as igr.rs draws them."""
    pick = torch.randint(0, POOL, (SURFACE_BATCH,), generator=generator)
    near = SPACE_BATCH - SPACE_BATCH // 2
    seeds = points[torch.randint(0, POOL, (near,), generator=generator)]
    near_points = seeds + NEAR_SIGMA * torch.randn(near, 3, generator=generator)
    uniform = 2.0 * torch.rand(SPACE_BATCH // 2, 3, generator=generator) - 1.0
    return torch.cat([points[pick], near_points, uniform]), normals[pick]


def safe_norm(v):
    # The same 1e-12 under the root as igr.rs: a finite gradient where the vector vanishes.
    return (v * v).sum(dim=1).add(1e-12).sqrt()


def loss(net, points, normals):
    u = points.requires_grad_(True)
    f = net(u)
    (g,) = torch.autograd.grad(f, u, grad_outputs=torch.ones_like(f), create_graph=True)
    on = normals.shape[0]
    surface = f[:on].abs().mean()
    normal = safe_norm(g[:on] - normals).mean()
    eikonal = (safe_norm(g) - 1.0).pow(2).mean()
    return surface + NORMAL_WEIGHT * normal + EIKONAL_WEIGHT * eikonal, surface


def step(net, optim, pool, generator):
    points, normals = batch(*pool, generator)
    total, surface = loss(net, points, normals)
    optim.zero_grad(set_to_none=True)
    total.backward()
    optim.step()
    return total.detach(), surface.detach()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, required=True)
    parser.add_argument("--steps", type=int, required=True)
    parser.add_argument("--warmup", type=int, required=True)
    parser.add_argument("--no-ftz", action="store_true", help="keep denormals (PyTorch's default)")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    if args.threads < 1 or args.steps < 1 or args.warmup < 0:
        parser.error("--threads and --steps must be at least 1, --warmup at least 0")

    # Inter-op threads must be set before any parallel work starts.
    torch.set_num_interop_threads(1)
    torch.set_num_threads(args.threads)
    ftz = False if args.no_ftz else torch.set_flush_denormal(True)

    generator = torch.Generator().manual_seed(args.seed)
    net = SdfNet(generator)
    optim = torch.optim.Adam(net.parameters(), lr=LEARNING_RATE, eps=1e-5)
    pool = surface_pool(generator)

    losses = [step(net, optim, pool, generator) for _ in range(args.warmup)]
    cpu0, t0 = time.process_time(), time.perf_counter()
    losses += [step(net, optim, pool, generator) for _ in range(args.steps)]
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0

    (first, first_surface), (last, last_surface) = losses[0], losses[-1]
    decreased = bool(last < first)
    print(
        json.dumps(
            {
                "framework": "pytorch",
                "threads": args.threads,
                "ftz": bool(ftz),
                "steps_per_second": round(args.steps / wall, 3),
                "ms_per_step": round(1e3 * wall / args.steps, 2),
                "cpu_over_wall": round(cpu / wall, 3),
                "first_loss": round(first.item(), 5),
                "last_loss": round(last.item(), 5),
                "first_surface_loss": round(first_surface.item(), 5),
                "last_surface_loss": round(last_surface.item(), 5),
                "loss_decreased": decreased,
                "torch": torch.__version__,
                "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            },
            separators=(",", ":"),
        )
    )
    if len(losses) >= 10 and not decreased:
        print(f"loss did not decrease: {first.item():.5f} -> {last.item():.5f}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
