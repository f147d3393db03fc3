"""HSN training speed on this machine: samples/s of a full training step (forward, backward, RAdam) for
each image encoder at the default resolution, and with a frozen encoder on cached features.

Usage: ``.venv/bin/python benchmarks/train_speed.py [--threads N] [--batch 64] [--steps 10]``.
``demo_conv_bf16_samples_per_s`` is the demo model with the encoder under bfloat16 autocast (``TrainConfig.precision``).
The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--steps", type=int, default=10)
    args = ap.parse_args()

    import torch

    from teleskill.skills.config import HSNConfig, demo_config
    from teleskill.skills.hsn import HSN

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    b = args.batch

    def rate(cfg: HSNConfig, cached: bool, autocast: torch.dtype | None = None) -> float:
        m = HSN(cfg).train()
        m.encoder_autocast = autocast
        opt = torch.optim.RAdam([p for p in m.parameters() if p.requires_grad], lr=3e-4)
        img = torch.randint(0, 256, (b, 3, *cfg.image_size), dtype=torch.uint8)
        s, a = torch.randn(b, 16), torch.randn(b, cfg.horizon, 9)
        mask, w = torch.ones(b, cfg.horizon), torch.ones(b)
        feat = m.encode_image(img).detach() if cached else None

        def step() -> None:
            kw = {"feat": feat} if cached else {"image": m.preprocess(img)}
            loss = m(s, a, mask, w, **kw)["loss"]
            opt.zero_grad()
            loss.backward()
            opt.step()

        for _ in range(2):
            step()
        t = time.perf_counter()
        for _ in range(args.steps):
            step()
        return args.steps * b / (time.perf_counter() - t)

    def feature_rate(cfg: HSNConfig) -> float:
        m = HSN(cfg).eval()
        img = torch.randint(0, 256, (b, 3, *cfg.image_size), dtype=torch.uint8)
        m.encode_image(img)
        t = time.perf_counter()
        with torch.no_grad():
            for _ in range(3):
                m.encode_image(img)
        return 3 * b / (time.perf_counter() - t)

    default = HSNConfig()
    res18 = HSNConfig(encoder="resnet18")
    res18_frozen = HSNConfig(encoder="resnet18", encoder_frozen=True)
    res18_224 = HSNConfig(encoder="resnet18", image_size=(224, 224), encoder_frozen=True)
    out = {
        "threads": args.threads,
        "batch": b,
        "image_size": list(default.image_size),
        "load_avg_1min": os.getloadavg()[0],
        "conv_samples_per_s": rate(default, cached=False),
        "demo_conv_samples_per_s": rate(demo_config().model, cached=False),
        "demo_conv_bf16_samples_per_s": rate(demo_config().model, cached=False, autocast=torch.bfloat16),
        "resnet18_samples_per_s": rate(res18, cached=False),
        "resnet18_frozen_samples_per_s": rate(res18_frozen, cached=False),
        "resnet18_frozen_cached_samples_per_s": rate(res18_frozen, cached=True),
        "resnet18_feature_extraction_images_per_s": feature_rate(res18),
        "resnet18_224_feature_extraction_images_per_s": feature_rate(res18_224),
    }
    for k, v in out.items():
        if k.endswith("_per_s"):
            print(f"{k:48s} {v:10.1f}")
    print(json.dumps({k: round(v, 1) if isinstance(v, float) else v for k, v in out.items()}))


if __name__ == "__main__":
    main()
