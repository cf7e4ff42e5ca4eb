"""Object segmentation: a small U-Net (semantic classes) plus connected components -> instances.

The network takes RGB and depth (4 channels) and is fully convolutional, so it is trained on
random crops and run on whole frames at their native size (a multiple of 16, 8 for the old ``unet3``). Instances are
the connected components of each class's mask; "stuff" classes (floor, wall) are one region
each. Two touching mugs therefore merge into one instance: the tracker and the reasoner see
one object until they separate (documented in README.md).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from .part_head import PartCandidates, PartHead
from .precision import check_precision, compute

DEPTH_SCALE_M = 3.0  # depth is fed as depth / DEPTH_SCALE_M, clipped to [0, 1.5]
STUFF_CLASSES = frozenset({"Floor", "Wall"})
INPUT_MULTIPLE = 16  # the networks' input sides are multiples of this (four 2x downsamplings)
# A region run (``LogitsMemo``) gives the network this much of the unchanged picture around the
# changed box, and takes back its logits this far out from the box: the rest of the crop is
# context, whose own logits lack what lies outside it.
REGION_CONTEXT_PX, REGION_PASTE_PX = 32, 8


@dataclass(slots=True, eq=False)
class LogitsMemo:
    """What one ``SegModel.predict`` call leaves for the next frame from the same camera pose:
    its logits at the frame's size (``full``: the frame at its own size, in a near view; it
    is ``logits`` itself otherwise) and the view's scale. The caller sets ``region`` (y0, y1,
    x0, x1) to the box outside which the next frame's picture is the same as this one's;
    ``predict`` then runs the network on that box alone (``REGION_CONTEXT_PX`` around it)
    and keeps these logits elsewhere. Why: from a still head, a carried or swinging mug
    changes a box of a few percent of the frame (live trials, one demo run: 96 % of the
    frames the network ran on had the camera where it was, the changed box a median 6 % of
    the frame), and the network ran on all of it."""

    region: tuple[int, int, int, int] | None = None
    logits: torch.Tensor | None = None
    full: torch.Tensor | None = None
    scale: float = 1.0
    model: object = None  # the model whose logits these are (a new model starts afresh)
    source: object = None  # what the caller says they are the logits of (Perception: the frame)
    regions_run: int = 0  # predict calls that ran the network on a region only


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


def _add_levels(net: nn.Module, b: int) -> None:
    """The U-Net below its first level, shared by both architectures (the attribute names are
    the state-dict keys of saved models: keep them)."""
    net.enc2 = _block(b, 2 * b)
    net.enc3 = _block(2 * b, 4 * b)
    net.mid = _block(4 * b, 8 * b)
    net.up3 = nn.ConvTranspose2d(8 * b, 4 * b, 2, stride=2)
    net.dec3 = _block(8 * b, 4 * b)
    net.up2 = nn.ConvTranspose2d(4 * b, 2 * b, 2, stride=2)
    net.dec2 = _block(4 * b, 2 * b)
    net.up1 = nn.ConvTranspose2d(2 * b, b, 2, stride=2)
    net.dec1 = _block(2 * b, b)


def _levels(net: nn.Module, e1: torch.Tensor) -> torch.Tensor:
    """Down three levels from the first level's features ``e1`` and back up, with skips."""
    e2 = net.enc2(F.max_pool2d(e1, 2))
    e3 = net.enc3(F.max_pool2d(e2, 2))
    m = net.mid(F.max_pool2d(e3, 2))
    d3 = net.dec3(torch.cat([net.up3(m), e3], 1))
    d2 = net.dec2(torch.cat([net.up2(d3), e2], 1))
    return net.dec1(torch.cat([net.up1(d2), e1], 1))


class UNet(nn.Module):
    """Architecture ``unet3`` (models seg-v0001/2): three down-sampling levels from full
    resolution; ``base`` channels at full resolution, doubling per level."""

    arch = "unet3"
    multiple = 8  # input sides must be multiples of this

    def __init__(self, num_classes: int, base: int = 16, in_channels: int = 4):
        super().__init__()
        b = base
        self.base, self.in_channels = base, in_channels
        self.enc1 = _block(in_channels, b)
        _add_levels(self, b)
        self.head = nn.Conv2d(b, num_classes, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        e1 = self.enc1(x)
        d1 = _levels(self, e1)
        return self.head(d1)


def _conv_bn_relu(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class HalfResUNet(nn.Module):
    """Architecture ``unet3-half`` (default since seg-v0003): the U-Net of ``unet3`` run from
    half resolution, with a thin full-resolution path around it.

    Full resolution is where ``unet3`` spent most of its time (a 16-channel double conv on
    each side at 320x240). Here a 3x3 stem (``full`` channels) sees full resolution, a
    stride-2 conv enters the U-Net (``base`` channels at half resolution, three more levels
    down to 1/16), and its half-resolution output is upsampled bilinearly and refined with the
    stem's features by one 3x3 conv, so edges of thin hooks follow the full-resolution image.
    About a third of ``unet3``'s multiply-adds at the same input size.
    """

    arch = "unet3-half"
    multiple = 16  # other input sizes are padded up to a multiple of this

    def __init__(self, num_classes: int, base: int = 16, in_channels: int = 4, full: int = 8):
        super().__init__()
        b, f = base, full
        self.base, self.in_channels, self.full = base, in_channels, full
        self.stem = _conv_bn_relu(in_channels, f)
        self.enc1 = nn.Sequential(*_conv_bn_relu(f, b, stride=2), *_conv_bn_relu(b, b))
        _add_levels(self, b)
        self.refine = _conv_bn_relu(b + f, f)
        self.head = nn.Conv2d(f, num_classes, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        ph, pw = -h % self.multiple, -w % self.multiple
        if ph or pw:  # e.g. 160x120: pad to the next multiple of 16, crop the logits back
            x = F.pad(x, (0, pw, 0, ph), mode="replicate")
        s = self.stem(x)
        e1 = self.enc1(s)
        d1 = _levels(self, e1)
        up = F.interpolate(d1, scale_factor=2, mode="bilinear", align_corners=False)
        return self.head(self.refine(torch.cat([up, s], 1)))[..., :h, :w]


ARCHITECTURES: dict[str, type[nn.Module]] = {UNet.arch: UNet, HalfResUNet.arch: HalfResUNet}
DEFAULT_ARCH = HalfResUNet.arch


def build_net(arch: str, num_classes: int, base: int = 16, in_channels: int = 4) -> nn.Module:
    """A fresh network of the named architecture; unknown names raise ``ValueError``."""
    if arch not in ARCHITECTURES:
        raise ValueError(f"unknown segmentation architecture {arch!r}; known: {sorted(ARCHITECTURES)}")
    return ARCHITECTURES[arch](num_classes, base, in_channels)


def to_input(rgb: np.ndarray, depth: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 + (H, W) metres -> (1, 4, H, W) float tensor."""
    x = np.empty((4, *depth.shape), np.float32)
    x[:3] = np.moveaxis(rgb, -1, 0) / 255.0
    x[3] = np.clip(depth / DEPTH_SCALE_M, 0.0, 1.5)
    return torch.from_numpy(x)[None]


@dataclass(frozen=True, slots=True, eq=False)
class SegModel:
    """A loaded segmentation model: the network, what its outputs mean, and learned parts."""

    net: nn.Module  # UNet or HalfResUNet; ``net.head`` is the final 1x1 conv (one logit per class)
    classes: tuple[str, ...]  # network outputs first (classes[0] is "background"), then parts
    input_size: tuple[int, int]  # (width, height) the network was trained for
    version: int = 0
    parts: tuple[PartHead, ...] = ()  # learned functional parts, each found inside its whole
    precision: str = "auto"  # of the network's arithmetic (precision.py)
    _cache: dict = field(default_factory=dict, init=False, repr=False)  # the folded inference network

    @property
    def part_of(self) -> tuple[tuple[str, str], ...]:
        """(part class, whole class) for each learned part."""
        return tuple((h.concept, h.whole) for h in self.parts)

    @property
    def net_classes(self) -> tuple[str, ...]:
        """The classes the whole-object network outputs (parts come from their heads)."""
        return self.classes[: len(self.classes) - len(self.parts)]

    def with_part(self, head: PartHead) -> "SegModel":
        """A copy that also finds ``head``'s part (a head for the same concept is replaced)."""
        if head.whole not in self.net_classes:
            raise ValueError(f"part {head.concept!r}: its whole {head.whole!r} is not a class of "
                             f"this network ({', '.join(self.net_classes)})")
        if head.concept in self.net_classes:
            raise ValueError(f"part {head.concept!r} is already a whole-object class")
        parts = tuple(h for h in self.parts if h.concept != head.concept) + (head,)
        return SegModel(self.net, self.net_classes + tuple(h.concept for h in parts),
                        self.input_size, self.version, parts, self.precision)

    def with_part_thresholds_at_most(self, threshold: float) -> "SegModel":
        """A copy whose part heads mark a pixel from ``threshold`` on where their own
        threshold is higher (the weights are shared)."""
        if all(h.threshold <= threshold for h in self.parts):
            return self
        return replace(self, parts=tuple(replace(h, threshold=min(h.threshold, threshold),
                                                 calibrated=h.sure)
                                         for h in self.parts))

    def at_precision(self, precision: str) -> "SegModel":
        """This model computing at ``precision`` (the weights are shared)."""
        check_precision(precision)
        return self if precision == self.precision else replace(self, precision=precision)

    def predict(self, rgb: np.ndarray, depth: np.ndarray,
                min_confidence: dict[str, float] | None = None,
                reclaim: tuple[tuple[str, str, float], ...] = (),
                part_reclaim: tuple[tuple[str, str, float], ...] = (),
                known: dict[str, np.ndarray] | None = None,
                near_view: tuple[float, float, tuple[str, ...]] = (0.0, 1.0, ()),
                searched_out: dict[str, np.ndarray] | None = None,
                memo: LogitsMemo | None = None,
                candidates_out: dict | None = None,
                part_wholes=None) -> np.ndarray:
        """Per-pixel class indices (H, W) int64 at the frame's own resolution; a learned part's
        pixels carry the part's index (its whole's mask is the union of both).
        ``min_confidence`` (class -> probability): a connected piece of such a class whose
        mean softmax probability is lower becomes background (``drop_unsure``). ``reclaim``:
        (from, to, probability) rules of ``reclaim_second_choice``. ``part_reclaim``: rules of
        the same kind whose pixels are only offered to the part heads of the rule's target
        class: those a head marks as its part become the part (and so the whole's); the rest
        keep their label. ``known`` (class -> bool mask): pixels whose class is known without
        the network (the robot's own gripper: self_filter.py); they take it before the part
        heads look, and no other pixel has that class: where the network says it elsewhere,
        its next most likely class stands. ``near_view`` (metres, scale, kept classes): a frame
        whose median depth is under the metres is shrunk by the scale before the network sees
        it (``view_scale``); where the frame at its own size says one of the kept classes, that
        stands (``near_view_logits``); the part heads still look inside the wholes of the frame at
        its own size, and ``searched_out``, if given, gets each part's whole class -> those
        pixels (bool) in a near view, for what is cut from the parts later
        (parts.cut_to_protrusion). ``memo``: the last call's logits, reused outside the
        changed region the caller set in it (``LogitsMemo``); this call's are left in it.
        ``candidates_out``, if given, gets each part class -> what its head marked before its
        share limit (``part_head.PartCandidates``). ``part_wholes``, if given, turns the whole
        class's connected pieces (``Segment``s) into the objects the heads look at, one crop
        each (perception splits them at depth jumps, as it does its objects)."""
        h, w = depth.shape
        part_reclaim = part_reclaim if self.parts else ()
        # the planes needed: each reclaim rule's target class, and the winning probability
        wanted = {self.net_classes.index(dst) for _src, dst, _p in reclaim + part_reclaim
                  if dst in self.net_classes}
        rules = (min_confidence, reclaim, known or {}, wanted, (h, w))
        with torch.inference_mode():
            scale = view_scale(depth, near_view[0], near_view[1])
            if memo is not None and memo.region is not None and self._memo_fits(memo, scale, (h, w)):
                logits, full = self._region_logits(rgb, depth, scale, near_view[2], memo)
            else:
                # the frame at its own size: for a far frame, and in a near one for its kept
                # classes and where the part heads look
                full = self.logits(rgb, depth) if scale >= 1.0 or near_view[2] or self.parts \
                    else None
                logits = full if scale >= 1.0 else \
                    self.near_view_logits(rgb, depth, scale, near_view[2], full)
            if memo is not None:
                memo.logits, memo.full, memo.scale, memo.model = logits, full, scale, self
                memo.region = None
            labels, probs = self._label_map(logits, *rules)
            # The part heads look inside the wholes the frame at its own size shows, also in a
            # near view: the shrunk view's extra Mug pixels are mostly where a mug meets its
            # hook, and a head marks hook there (session 28: part precision on hooks 0.91 ->
            # 0.85 when it searched them; perception README).
            own_size = logits is full or not self.parts
            searched, part_probs = (labels, probs) if own_size else self._label_map(full, *rules)
        if part_reclaim:
            searched = searched.copy()
            reclaim_second_choice(searched, part_probs, self.net_classes, part_reclaim)
        for head in self.parts:
            whole_idx, part_idx = self.classes.index(head.whole), self.classes.index(head.concept)
            is_whole = (searched == whole_idx).astype(np.uint8)  # 1 = the whole's class
            if searched_out is not None and not own_size:
                searched_out[head.whole] = is_whole.astype(bool)
            pieces = instances(is_whole, ("", head.whole))
            objects = [seg.mask for seg in (pieces if part_wholes is None else part_wholes(pieces))]
            candidates = None
            if candidates_out is not None:
                candidates = PartCandidates(np.zeros((h, w), bool), np.zeros((h, w), np.float32),
                                            head.max_share, head.sure)
                candidates_out[head.concept] = candidates
            with compute(self.precision):  # the heads' arithmetic too (precision.py)
                found_parts = head.find(depth, objects, candidates)
            for found in found_parts:
                labels[found] = part_idx
        return labels

    def _label_map(self, logits: torch.Tensor, min_confidence, reclaim, known, wanted,
                   shape: tuple[int, int]) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        """Class indices (H, W) int64 at the frame's size from ``logits`` under ``predict``'s
        rules (known classes, reclaim, min_confidence), and the probability planes ``wanted``."""
        h, w = shape
        labels = logits.argmax(1)[0].numpy()
        labels = self._without_known_elsewhere(labels, logits, known, shape)
        soft = logits.softmax(1)[0] if (min_confidence or wanted) else None
        conf = soft.amax(0).numpy() if min_confidence else None
        probs = {i: soft[i].numpy() for i in wanted}
        if labels.shape != (h, w):
            size = lambda a: cv2.resize(a, (w, h), interpolation=cv2.INTER_NEAREST)  # noqa: E731
            labels = size(labels.astype(np.uint8))
            conf = None if conf is None else size(conf)
            probs = {i: size(p) for i, p in probs.items()}
        labels = labels.astype(np.int64)
        if reclaim:
            reclaim_second_choice(labels, probs, self.net_classes, reclaim)
        if conf is not None:
            drop_unsure(labels, conf, self.net_classes, min_confidence)
        for name, mask in known.items():
            if name in self.net_classes:
                labels[mask] = self.net_classes.index(name)
        return labels, probs

    def _without_known_elsewhere(self, labels: np.ndarray, logits: torch.Tensor,
                                 known: dict[str, np.ndarray], shape: tuple[int, int]) -> np.ndarray:
        """``labels`` (the network's size) with each known class's pixels outside its known
        mask given their second most likely class: the gripper is where the robot says it
        is, so a "gripper" elsewhere is a mistake (perception bench: 7 % of the pixels the
        network called Gripper were mug)."""
        for name, mask in known.items():
            if name not in self.net_classes:
                continue
            idx = self.net_classes.index(name)
            if mask.shape != labels.shape:
                mask = cv2.resize(mask.view(np.uint8), labels.shape[::-1],
                                  interpolation=cv2.INTER_NEAREST).astype(bool)
            stray = (labels == idx) & ~mask
            if stray.any():
                others = logits[0].clone()
                others[idx] = -torch.inf
                labels = labels.copy()
                labels[stray] = others.argmax(0).numpy()[stray]
        return labels

    def _memo_fits(self, memo: LogitsMemo, scale: float, shape: tuple[int, int]) -> bool:
        """Whether ``memo`` holds this model's logits of a frame like this one: the same size
        (the network's own: a region is cut from the frame as it is) and view scale."""
        return (memo.model is self and memo.logits is not None and memo.scale == scale
                and tuple(memo.logits.shape[2:]) == shape and shape[::-1] == tuple(self.input_size))

    def _region_logits(self, rgb: np.ndarray, depth: np.ndarray, scale: float,
                       keep: tuple[str, ...], memo: LogitsMemo) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(logits, full) as ``predict`` computes them, with the network run on the crop around
        ``memo.region`` only and ``memo``'s logits kept elsewhere. The crop starts on the
        network's stride grid, so that inside it the network samples the pixels the whole
        frame's run would."""
        h, w = depth.shape
        y0, y1, x0, x1 = memo.region
        a, m, p = INPUT_MULTIPLE, REGION_CONTEXT_PX, REGION_PASTE_PX
        cy0, cx0 = max(0, (y0 - m) // a * a), max(0, (x0 - m) // a * a)
        cy1, cx1 = min(h, -(-(y1 + m) // a) * a), min(w, -(-(x1 + m) // a) * a)
        rgb_c = np.ascontiguousarray(rgb[cy0:cy1, cx0:cx1])
        depth_c = np.ascontiguousarray(depth[cy0:cy1, cx0:cx1])
        full_c = self.logits(rgb_c, depth_c, at_input_size=False) if memo.full is not None else None
        out_c = full_c if scale >= 1.0 else self.near_view_logits(
            rgb_c, depth_c, scale, keep, full_c, at_input_size=False)
        py0, py1, px0, px1 = max(cy0, y0 - p), min(cy1, y1 + p), max(cx0, x0 - p), min(cx1, x1 + p)
        inner = (..., slice(py0 - cy0, py1 - cy0), slice(px0 - cx0, px1 - cx0))
        logits = memo.logits.clone()
        logits[..., py0:py1, px0:px1] = out_c[inner]
        full = None
        if memo.full is memo.logits:
            full = logits
        elif memo.full is not None:
            full = memo.full.clone()
            full[..., py0:py1, px0:px1] = full_c[inner]
        memo.regions_run += 1
        return logits, full

    def logits(self, rgb: np.ndarray, depth: np.ndarray, scale: float = 1.0,
               at_input_size: bool = True) -> torch.Tensor:
        """(1, K, h, w) raw outputs at the network's input size (no gradients). With ``scale``
        under 1 the frame is shrunk by it, as if seen from 1 / scale times as far (depths
        too), and the outputs are those of the shrunk frame (``round(scale * size)``). The
        network is fully convolutional: it runs on the small frame itself, mirrored out at
        its edges only to the next multiple of its stride. ``at_input_size=False``: the
        picture as it is (a crop of a frame), not resized to the input size first."""
        h, w = depth.shape
        iw, ih = self.input_size if at_input_size else (w, h)
        if (w, h) != (iw, ih):
            rgb_in = cv2.resize(rgb, (iw, ih), interpolation=cv2.INTER_AREA)
            depth_in = cv2.resize(depth, (iw, ih), interpolation=cv2.INTER_NEAREST)
        else:
            rgb_in, depth_in = rgb, depth
        box = None
        if scale < 1.0:
            sw, sh = round(iw * scale), round(ih * scale)
            pw, ph = -sw % INPUT_MULTIPLE, -sh % INPUT_MULTIPLE
            box = (ph // 2, ph // 2 + sh, pw // 2, pw // 2 + sw)
            border = (ph // 2, ph - ph // 2, pw // 2, pw - pw // 2, cv2.BORDER_REFLECT_101)
            rgb_in = cv2.copyMakeBorder(cv2.resize(rgb_in, (sw, sh), interpolation=cv2.INTER_AREA), *border)
            small = cv2.resize(depth_in, (sw, sh), interpolation=cv2.INTER_NEAREST) / np.float32(scale)
            depth_in = cv2.copyMakeBorder(small, *border)
        x = to_input(rgb_in, depth_in).contiguous(memory_format=torch.channels_last)
        with torch.inference_mode(), compute(self.precision):
            out = self._inference_net()(x).float()
        return out if box is None else out[:, :, box[0]:box[1], box[2]:box[3]]

    def near_view_logits(self, rgb: np.ndarray, depth: np.ndarray, scale: float,
                         keep: tuple[str, ...], full: torch.Tensor | None = None,
                         at_input_size: bool = True) -> torch.Tensor:
        """(1, K, H, W) logits at the frame's size of the frame shrunk by ``scale``, resized
        back bilinearly (a nearest-neighbour label map would move mask edges by up to a pixel,
        and contact reads them); where the frame at its own size says a class in ``keep``,
        its logits there (``full``: the frame's own logits, if already computed). Why keep:
        shrunk, a mug's handle is a few pixels thinner and falls out of the mug's mask
        (perception README)."""
        h, w = depth.shape
        out = F.interpolate(self.logits(rgb, depth, scale, at_input_size), size=(h, w),
                            mode="bilinear", align_corners=False)
        idx = [self.net_classes.index(c) for c in keep if c in self.net_classes]
        if idx:
            full = self.logits(rgb, depth, at_input_size=at_input_size) if full is None else full
            if full.shape[2:] != (h, w):
                full = F.interpolate(full, size=(h, w), mode="bilinear", align_corners=False)
            kept = torch.isin(full.argmax(1, keepdim=True), torch.tensor(idx))
            out = torch.where(kept, full, out)
        return out

    def _inference_net(self) -> nn.Module:
        """The network with each batch norm folded into the convolution before it, in
        channels_last: same outputs (within 2e-5), about a quarter less time at 320x240 (35 ->
        26 ms measured, 2 threads), and oneDNN's CPU convolutions run about twice as fast on
        NHWC tensors. Built once; ``forget_inference_net`` after training ``net`` in place."""
        fused = self._cache.get("fused")
        if fused is None:
            self.net.eval()
            fused = fold_batch_norms(self.net).to(memory_format=torch.channels_last)
            self._cache["fused"] = fused
        return fused

    def forget_inference_net(self) -> None:
        self._cache.clear()


def view_scale(depth: np.ndarray, near_m: float, scale: float) -> float:
    """``scale`` for a frame whose median depth (of a 4x4-strided sample of its pixels with
    depth) is under ``near_m``, else 1; 1 with ``near_m`` 0.

    Why: the base network is trained on views from 0.6-1.6 m (dataset.random_view), and the
    agent's goals look from 0.45-0.55 m, where mugs and hooks are larger than any it saw.
    Shrunk, such a view shows them at the sizes it knows (perception README, session 28)."""
    if near_m <= 0.0 or scale >= 1.0:
        return 1.0
    sample = depth[::4, ::4]
    sample = sample[np.isfinite(sample) & (sample > 0)]
    if sample.size == 0:
        return 1.0
    return scale if float(np.median(sample)) < near_m else 1.0


def reclaim_second_choice(labels: np.ndarray, probs, classes: tuple[str, ...],
                          rules: tuple[tuple[str, str, float], ...]) -> None:
    """For each rule (``src``, ``dst``, ``min_prob``): pixels labelled ``src`` whose
    probability of ``dst`` (``probs[i]``: the (H, W) probability of class ``i``, an array of
    all or a dict of the rules' targets) is at least ``min_prob``, in 8-connected pieces that
    touch a ``dst`` region, become ``dst`` (in place).

    Why (Hook -> Mug; off by default: PerceptionConfig.hook_as_mug_min_prob says why): the
    handle of a hanging mug, with the hook through it, was labelled Hook in every miss of
    the learned part on hanging mugs (9 of 37 bench views), and the head marks a part inside
    the mug's mask only. On those handle pixels the network's Mug probability was 0.05-0.32
    on average, on true hook pixels next to a hanging mug 0.003-0.035
    (part_learning/README.md)."""
    for src, dst, min_prob in rules:
        if src not in classes or dst not in classes:
            continue
        si, di = classes.index(src), classes.index(dst)
        cand = (labels == si) & (probs[di] >= min_prob)
        target = labels == di
        if not cand.any() or not target.any():
            continue
        n, comp = cv2.connectedComponents(cand.astype(np.uint8), connectivity=8)
        beside = cv2.dilate(target.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        touching = np.unique(comp[beside & cand])
        touching = touching[touching > 0]
        if len(touching):
            labels[np.isin(comp, touching)] = di


def drop_unsure(labels: np.ndarray, conf: np.ndarray, classes: tuple[str, ...],
                min_confidence: dict[str, float]) -> None:
    """Set to background (0), in place, each 8-connected piece of a class in
    ``min_confidence`` whose mean probability ``conf`` (the winning class's, per pixel) is
    below the class's floor. Why: the network's mistakes are mostly small unsure pieces - on
    close views of the demo's hook wall, 74 "mugs" of 196 lay on hooks, the wall or the
    floor, with a mean Mug probability under 0.6 for 67 of them and for none of the 122 real
    ones (perception/README.md)."""
    for name, floor in min_confidence.items():
        if name not in classes:
            continue
        idx = classes.index(name)
        mask = labels == idx
        if not mask.any():
            continue
        n, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
        flat = comp.ravel()
        sums = np.bincount(flat, weights=conf.ravel(), minlength=n)
        counts = np.bincount(flat, minlength=n)
        unsure = (sums / np.maximum(counts, 1)) < floor
        unsure[0] = False  # the component of everything else
        if unsure.any():
            labels[unsure[comp]] = 0


def fold_batch_norms(net: nn.Module) -> nn.Module:
    """A copy of ``net`` (in eval mode) whose Conv2d + BatchNorm2d pairs inside its Sequential
    blocks are single convolutions."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval
    out = copy.deepcopy(net).eval()
    for module in out.modules():
        if not isinstance(module, nn.Sequential):
            continue
        layers = list(module)
        for i in range(len(layers) - 1):
            if isinstance(layers[i], nn.Conv2d) and isinstance(layers[i + 1], nn.BatchNorm2d):
                module[i] = fuse_conv_bn_eval(layers[i], layers[i + 1])
                module[i + 1] = nn.Identity()
    return out


@dataclass(frozen=True, slots=True, eq=False)
class Segment:
    class_name: str
    mask: np.ndarray  # (H, W) bool
    area: int


def instances(
    labels: np.ndarray, classes: tuple[str, ...], min_area: int = 20
) -> list[Segment]:
    """Connected components of each non-background class; stuff classes stay one segment."""
    out: list[Segment] = []
    for idx, name in enumerate(classes):
        if idx == 0:
            continue
        cls_mask = labels == idx
        area = int(cls_mask.sum())
        if area < min_area:
            continue
        if name in STUFF_CLASSES:
            out.append(Segment(name, cls_mask, area))
            continue
        # labels and a bincount, not connectedComponentsWithStats: the same segments in about
        # a fifth less time (18 views of the demo's scene, six alternating rounds: ratio 0.79)
        n, comp = cv2.connectedComponents(cls_mask.view(np.uint8), connectivity=8)
        areas = np.bincount(comp.ravel(), minlength=n)
        for c in np.flatnonzero(areas[1:] >= min_area) + 1:
            out.append(Segment(name, comp == c, int(areas[c])))
    return out
