"""Turn a 2D3D-MATR PyTorch checkpoint (.pth / .pth.tar) into a plain safetensors state dict.

Usage: python convert_checkpoint.py INPUT.pth OUTPUT.safetensors [--unsafe-pickle]

Run by `glass convert-checkpoint` with the torch venv's python (reading a pickle needs torch).
The checkpoint may be the state dict itself or a dict holding it under "model" or "state_dict"
(2D3D-MATR's trainer saves {"model": ..., "optimizer": ..., "epoch": ...}). Only tensors are
written, with their keys unchanged; glass applies its documented name map when importing.
By default the pickle is read with torch.load(weights_only=True), which refuses arbitrary
objects; --unsafe-pickle allows a full unpickle for checkpoints that need it (only for files you
trust).
"""

import json
import sys

import torch
from safetensors.torch import save_file


def find_state_dict(obj):
    if isinstance(obj, dict):
        for key in ("model", "state_dict", "model_state_dict"):
            if key in obj and isinstance(obj[key], dict):
                return obj[key]
        if obj and all(isinstance(v, torch.Tensor) for v in obj.values()):
            return obj
    raise SystemExit("no state dict found: expected a dict of tensors or one under 'model' / 'state_dict'")


def main(argv):
    args = [a for a in argv if not a.startswith("--")]
    if len(args) != 2:
        raise SystemExit(__doc__)
    unsafe = "--unsafe-pickle" in argv
    obj = torch.load(args[0], map_location="cpu", weights_only=not unsafe)
    state = find_state_dict(obj)
    tensors = {k: v.detach().contiguous() for k, v in state.items() if isinstance(v, torch.Tensor)}
    save_file(tensors, args[1])
    print(json.dumps({"tensors": len(tensors), "parameters": sum(v.numel() for v in tensors.values())}))


if __name__ == "__main__":
    main(sys.argv[1:])
