"""The CUDA-graph runner's feature pool in `aramvs infer`: which slot holds which view
(aramvs.pipeline._infer_features.FeatureSlots), the pool's tensors (aramvs.pipeline._infer_pool),
the runner's steps with it (torch.cuda stood in for on the CPU) and its maps against the plain
network's."""
from __future__ import annotations

import random
import time

import numpy as np
import pytest
import torch

from _pipelinefixtures import fake_cuda_graphs

from aramvs.data.datasets import item_image, item_views
from aramvs.pipeline._infer_features import FeatureCache, FeatureSlots
from aramvs.pipeline._infer_pool import FeaturePool


def _check_serves(slots: FeatureSlots, schedule) -> list[int]:
    """Run every item through ``slots``, tracking what each slot holds; every view must find
    its own maps. Returns the computed count per item."""
    held: dict[int, int] = {}  # slot -> view whose maps it holds
    counts = []
    for step, views in enumerate(schedule):
        got, new = slots.assign(step)
        assert len(got) == len(views) and all(0 <= s < slots.slots for s in got)
        for pos, s in new:
            held[s] = views[pos]
        assert [held[s] for s in got] == list(views)
        assert len(set(got)) == len(set(views))  # distinct views, distinct slots
        counts.append(len(new))
    return counts


def _random_schedule(rng, n_views=12, n_items=20, per_item=4):
    return [rng.sample(range(n_views), per_item) for _ in range(n_items)]


class TestFeatureSlots:
    def test_every_view_finds_its_maps(self):
        rng = random.Random(0)
        for _ in range(30):
            schedule = _random_schedule(rng, per_item=rng.randint(1, 5))
            slots = FeatureSlots(schedule, rng.randint(5, 14))
            counts = _check_serves(slots, schedule)
            assert slots.computed == sum(counts)
            assert slots.computed + slots.reused == sum(len(v) for v in schedule)

    def test_enough_slots_compute_each_view_once(self):
        schedule = _random_schedule(random.Random(1))
        slots = FeatureSlots(schedule, FeatureSlots.distinct_views(schedule))
        _check_serves(slots, schedule)
        assert slots.computed == FeatureSlots.distinct_views(schedule)

    def test_evicts_the_view_needed_again_last(self):
        # two slots beyond the item: after [0, 1, 2] the next item needs 3; 1 is used again
        # at step 2, 2 at step 3, 0 never: 0 gives way first, then 2 (needed last)
        schedule = [[0, 1, 2], [3, 1], [1, 4], [2]]
        slots = FeatureSlots(schedule, 3)
        _check_serves(slots, schedule)
        assert slots.computed == 5  # 0, 1, 2, 3, 4: each once

    def test_as_good_as_the_eager_cache(self):
        """The same rule as FeatureCache: with the pool one item larger than the cache's
        capacity, the same views are computed on DTU's pattern (each view with its neighbours)."""
        n, per = 30, 7
        schedule = [[v] + [(v + d) % n for d in (1, -1, 2, -2, 3, -3)] for v in range(n)]
        for cap in (3, 8, 15):
            cache = FeatureCache(lambda im: [torch.zeros(1)], schedule, cap * 4)
            for step, views in enumerate(schedule):
                cache.features(step, torch.zeros(len(views), 1))
            slots = FeatureSlots(schedule, cap + per)
            _check_serves(slots, schedule)
            assert slots.computed <= cache.computed

    def test_a_repeated_view_takes_one_slot(self):
        slots = FeatureSlots([[5, 5, 6]], 2)
        got, new = slots.assign(0)
        assert got[0] == got[1] != got[2] and len(new) == 2

    def test_errors(self):
        with pytest.raises(ValueError, match="2 slots cannot hold an item of 3"):
            FeatureSlots([[0, 1, 2]], 2)
        slots = FeatureSlots([[0, 1], [1, 2], [2, 3]], 3)
        slots.assign(1)  # an item may be skipped
        with pytest.raises(ValueError, match="item 0 asked for after item 1"):
            slots.assign(0)
        with pytest.raises(ValueError, match="asked for after"):
            slots.assign(3)


def _extract(images):
    """A stand-in feature network: a channels-last map and a plain one per image."""
    assert images.shape[0] == 1
    a = torch.cat([images, images * 2], 1).contiguous(memory_format=torch.channels_last)  # [1, 6, H, W]
    return [a, images[:, :1, ::2, ::2] + 1]


class TestFeaturePool:
    def _pool(self, budget, schedule=((0, 1), (1, 2), (2, 3))):
        return FeaturePool(_extract, schedule, budget)

    def test_store_and_gather_keep_values_and_layout(self):
        pool = self._pool(1 << 20)
        imgs = torch.rand(1, 2, 3, 4, 6)
        first = _extract(imgs[0, :1])
        assert pool.make(first, imgs, torch.device("cpu"))
        assert pool.slots.slots == 4 and pool.image_shape == (3, 4, 6)  # the run's 4 views, under the budget
        assert tuple(pool.maps[0].shape) == (4, 4, 6, 6) and tuple(pool.maps[1].shape) == (4, 1, 2, 3)
        maps1 = _extract(imgs[0, 1:2])
        pool.store(first, torch.tensor([2]))
        pool.store(maps1, torch.tensor([0]))
        out = pool.gather(torch.tensor([0, 2]))
        assert torch.equal(out[0], torch.cat([maps1[0], first[0]])) and torch.equal(out[1], torch.cat([maps1[1],
                                                                                                       first[1]]))
        assert out[0].is_contiguous(memory_format=torch.channels_last)  # as the feature network gave it
        assert pool.nbytes == sum(m.numel() * 4 for m in pool.maps)
        assert pool.serves(imgs) and not pool.serves(torch.rand(1, 2, 3, 8, 6))

    def test_slots_within_the_budget(self):
        imgs = torch.rand(1, 2, 3, 4, 6)
        first = _extract(imgs[0, :1])
        per_image = sum(m.numel() * 4 for m in first)
        pool = self._pool(3 * per_image + 5)
        assert pool.make(first, imgs, torch.device("cpu")) and pool.slots.slots == 3

    def test_too_small_a_budget_disables_it(self):
        imgs = torch.rand(1, 2, 3, 4, 6)
        first = _extract(imgs[0, :1])
        pool = self._pool(2 * sum(m.numel() * 4 for m in first))
        assert not pool.make(first, imgs, torch.device("cpu"))
        assert "holds 2 views' maps" in pool.disabled and "one item's 2" in pool.disabled
        assert not pool.serves(imgs) and pool.maps is None

    def test_a_run_of_one_item_takes_the_plain_network(self):
        pool = self._pool(1 << 20, schedule=((0, 1),))
        assert not pool.serves(torch.rand(1, 2, 3, 4, 6)) and pool.disabled is None

    def test_bad_budget(self):
        with pytest.raises(ValueError, match="budget_bytes"):
            self._pool(-1)


@pytest.fixture
def fake_cuda(monkeypatch):
    return fake_cuda_graphs(monkeypatch)


class _Model:
    """A stand-in network: the feature maps given are summed per view into the depth."""

    def __init__(self):
        self.calls, self.extracted = [], []

    def extract_features(self, images):
        self.extracted.append(float(images[0, 0, 0, 0]))
        return _extract(images)

    def __call__(self, images, K, E, r, features=None, check_values=True):
        assert check_values is False and features is not None
        self.calls.append((images, [f.clone() for f in features]))
        return {"depth": features[1].sum(1)[None]}


def _item(views, size=(4, 6)):
    """The batched inputs of an item whose images hold their view id."""
    n = len(views)
    images = torch.stack([torch.full((3, *size), float(v)) for v in views])[None]
    return images, torch.eye(3).expand(1, n, 3, 3), torch.eye(4).expand(1, n, 4, 4), torch.tensor([[1.0, 2.0]])


class TestPooledRunner:
    SCHEDULE = [[0, 1, 2], [1, 2, 3], [2, 3, 4], [3, 4, 0]]

    def test_eager_then_two_graphs_then_replays(self, fake_cuda):
        from aramvs.pipeline._infer_graph import GraphedNetwork

        model = _Model()
        pool = FeaturePool(model.extract_features, self.SCHEDULE, 1 << 20)
        g = GraphedNetwork(model, "off", torch.device("cpu"), pool)
        g(*_item(self.SCHEDULE[0]), step=0)  # eager: the three views' maps into the pool
        assert model.extracted == [0.0, 1.0, 2.0] and pool.slots.slots == 5
        images, feats = model.calls[0]
        assert images.shape == (1, 3, 3, 4, 6) and images.stride(1) == 0  # the reference, seen three times
        assert torch.equal(feats[1][:, 0], torch.tensor([1.0, 2.0, 3.0])[:, None, None].expand(3, 2, 3))
        g(*_item(self.SCHEDULE[1]), step=1)  # captured (bodies run once here), then replayed
        state = next(iter(g._shapes.values()))
        assert fake_cuda["captures"] == 2 and state.feature_graph.replays == 1 and g.replays == 1
        assert torch.equal(state.feature_inputs["image"], torch.full((1, 3, 4, 6), 3.0))  # view 3, the new one
        slot3 = int(state.feature_inputs["slot"])
        assert state.inputs["idx"].tolist()[2] == slot3 and torch.equal(state.inputs["ref"], torch.ones(1, 1, 3, 4, 6))
        calls = len(model.calls)
        g(*_item(self.SCHEDULE[2]), step=2)  # replays only: the feature graph once (view 4), the rest once
        assert len(model.calls) == calls and state.feature_graph.replays == 2 and g.replays == 2
        assert torch.equal(state.feature_inputs["image"], torch.full((1, 3, 4, 6), 4.0))
        g(*_item(self.SCHEDULE[3]), step=3)  # every view held: the feature graph not replayed
        assert state.feature_graph.replays == 2 and g.replays == 3
        assert len(set(state.inputs["idx"].tolist())) == 3
        assert pool.slots.computed == 5 and pool.slots.reused == 7
        g.close()

    def test_items_of_the_images_read_alone_give_the_whole_items_maps(self, fake_cuda):
        """Items holding only the images their pass reads ([1, n, 3, H, W] with their
        "images_read", as the reading threads stack them) run the same graphs and give the
        same maps as the items with every image."""
        from aramvs.pipeline._infer_graph import GraphedNetwork

        runs = []
        for lean in (False, True):
            model = _Model()
            pool = FeaturePool(model.extract_features, self.SCHEDULE, 1 << 20)
            g = GraphedNetwork(model, "off", torch.device("cpu"), pool)
            outs = [g(*_item(self.SCHEDULE[0]), step=0)["depth"].clone()]  # the first: every image
            for step in (1, 2, 3):
                images, K, E, r = _item(self.SCHEDULE[step])
                read = None
                if lean:
                    read = pool.images_needed(step)
                    images = images[:, list(read)].clone()
                    assert images.shape[1] == len(read) < 3
                outs.append(g(images, K, E, r, step=step, images_read=read)["depth"].clone())
            runs.append((outs, model.extracted, g.replays, fake_cuda["captures"], len(g._shapes)))
            g.close()
        (whole, ex_w, rep_w, cap_w, shapes_w), (lean, ex_l, rep_l, cap_l, shapes_l) = runs
        assert all(torch.equal(a, b) for a, b in zip(whole, lean))
        assert ex_w == ex_l and rep_w == rep_l == 3 and shapes_w == shapes_l == 1
        assert cap_l - cap_w == cap_w  # the lean run captured as many graphs (two)

    def test_another_size_runs_the_whole_network(self, fake_cuda):
        from aramvs.pipeline._infer_graph import GraphedNetwork

        model = _Model()
        pool = FeaturePool(model.extract_features, self.SCHEDULE, 1 << 20)
        g = GraphedNetwork(model, "off", torch.device("cpu"), pool)
        g(*_item(self.SCHEDULE[0]), step=0)
        with pytest.raises(AssertionError):  # the stand-in insists on features: the plain pass was asked for
            g(*_item(self.SCHEDULE[1], size=(8, 6)), step=1)
        assert pool.slots.computed == 3  # the other size took no slots
        g.close()

    def test_a_disabled_pool_runs_the_whole_network(self, fake_cuda):
        from aramvs.pipeline._infer_graph import GraphedNetwork

        seen = []

        class Plain(_Model):
            def __call__(self, images, K, E, r, features=None, check_values=True):
                seen.append(features)
                return {"depth": images.sum((1, 2))}

        model = Plain()
        pool = FeaturePool(model.extract_features, self.SCHEDULE, 1)  # room for nothing
        g = GraphedNetwork(model, "off", torch.device("cpu"), pool)
        g(*_item(self.SCHEDULE[0]), step=0)
        assert seen == [None] and pool.disabled is not None
        g(*_item(self.SCHEDULE[1]), step=1)
        g(*_item(self.SCHEDULE[2]), step=2)
        assert seen == [None, None] and g.replays == 2  # eager, captured (whole network), replayed
        g.close()


class TestPooledMapsCPU:
    def test_the_pooled_pass_gives_the_plain_maps(self, scene, ckpt, fake_cuda):
        """Eager from the pool (as after a failed capture) on the real network: the same depth
        maps as the network on its views (float32 on the CPU: the same numbers)."""
        from aramvs.checkpoint import build_model, load_checkpoint
        from aramvs.data.datasets import SceneDataset
        from aramvs.pipeline._infer_graph import INPUTS, GraphedNetwork

        model = build_model(load_checkpoint(ckpt), backend="torch").eval()
        ds = SceneDataset(scene, num_src=2, allow_fewer=True, load_gt=False, multiple=64)
        todo = list(range(len(ds)))
        pool = FeaturePool(model.extract_features, [ds.view_ids(i) for i in todo], 1 << 30)
        g = GraphedNetwork(model, "off", torch.device("cpu"), pool)
        g.failure = "stood in: eager from the pool"
        for step, i in enumerate(todo):
            item = ds[i]
            batch = [item[k][None] for k in INPUTS]
            with torch.no_grad():
                want = model(*batch, check_values=False)
            got = g(*batch, step=step)
            assert torch.equal(got["depth"], want["depth"]) and torch.equal(got["confidence"], want["confidence"])
        assert pool.slots.computed == len({v for i in todo for v in ds.view_ids(i)})
        g.close()


class TestPackedInputs:
    def test_round_trip(self):
        from aramvs.pipeline._infer_graph import pack_inputs, packed_size, unpack_inputs

        K, E, r = torch.rand(3, 3, 3), torch.rand(3, 4, 4), torch.tensor([1.0, 2.0])
        p = pack_inputs(K, E, r)
        assert p.shape == (packed_size(3),) and p.dtype == torch.float32
        k, e, rr, slots = unpack_inputs(p, 3)
        assert torch.equal(k, K[None]) and torch.equal(e, E[None]) and torch.equal(rr, r[None])
        assert torch.equal(slots, torch.zeros(3)) and slots.data_ptr() == p[-3:].data_ptr()  # views
        assert pack_inputs(K.double(), E, r) is None

    def test_the_reading_thread_packs_for_cuda(self, model_and_item, scene, monkeypatch):
        from aramvs.data.datasets import SceneDataset
        from aramvs.pipeline._infer_graph import unpack_inputs
        from aramvs.pipeline._infer_read import load_item

        model, _ = model_and_item
        pinned = []
        # no page-locked memory here: a clone stands in for it
        monkeypatch.setattr(torch.Tensor, "pin_memory", lambda self, *a: pinned.append(self.shape) or self.clone())
        ds = SceneDataset(scene, num_src=2, allow_fewer=True, load_gt=False, multiple=64)
        item = load_item(ds, 1, True, model)
        K, E, r, _ = unpack_inputs(item["packed"], item["intrinsics"].shape[0])
        assert torch.equal(K, item["batched"]["intrinsics"]) and torch.equal(E, item["batched"]["extrinsics"])
        assert torch.equal(r, item["batched"]["depth_range"])
        # what goes to the device is pinned in two blocks: the images, and the packed buffer the
        # batched small inputs are views of
        assert sorted(pinned, key=len) == [item["packed"].shape, item["images"].shape]
        p0, p1 = item["packed"].data_ptr(), item["packed"].data_ptr() + item["packed"].nbytes
        assert all(p0 <= item["batched"][k].data_ptr() < p1 for k in ("intrinsics", "extrinsics", "depth_range"))
        assert torch.equal(item["batched"]["images"][0], item["images"])
        assert torch.equal(item["batched"]["intrinsics"][0], item["intrinsics"])
        assert "packed" not in load_item(ds, 1, False, model)  # the CPU: no graph runner

    def test_a_pooled_replay_copies_one_buffer(self, fake_cuda):
        from aramvs.pipeline._infer_graph import GraphedNetwork, pack_inputs

        model = _Model()
        pool = FeaturePool(model.extract_features, TestPooledRunner.SCHEDULE, 1 << 20)
        g = GraphedNetwork(model, "off", torch.device("cpu"), pool)

        def run(step, scale=1.0):
            images, K, E, r = _item(TestPooledRunner.SCHEDULE[step])
            K, E = K * scale, E * scale
            packed = pack_inputs(K[0], E[0], r[0])
            g(images, K, E, r, step=step, packed=packed)
            return packed

        run(0)
        packed = run(1)
        state = next(iter(g._shapes.values()))
        assert state.packed is not None and state.inputs["intrinsics"].data_ptr() == state.packed.data_ptr()
        assert state.inputs["idx"].tolist() == packed[-3:].tolist()  # the slots, written into the item's buffer
        packed = run(2, scale=2.0)
        assert torch.equal(state.inputs["intrinsics"], 2 * torch.eye(3).expand(1, 3, 3, 3))
        assert sorted(state.inputs["idx"].long().tolist()) == sorted(set(state.inputs["idx"].long().tolist()))
        assert state.inputs["idx"].tolist() == packed[-3:].tolist()
        g.close()


class TestImagesNeeded:
    """With the pool made, an item's pass reads its reference and its new views' images only,
    so the reading threads stack just those (FeaturePool.images_needed)."""

    SCHEDULE = [[0, 1, 2], [1, 2, 3], [2, 3, 4], [3, 4, 0], [4, 0, 1]]

    @pytest.mark.parametrize("slots", [3, 4, 5])
    def test_new_positions_are_what_assign_gives(self, slots):
        rng = np.random.default_rng(slots)
        schedule = [list(rng.choice(9, 3, replace=False)) for _ in range(20)]
        fs = FeatureSlots(schedule, slots)
        plan = fs.new_positions()
        assert fs.computed == 0  # the policy itself is untouched
        for step in range(len(schedule)):
            assert plan[step] == tuple(pos for pos, _ in fs.assign(step)[1])

    def test_none_until_the_pool_is_made_then_the_reference_and_the_new_views(self):
        model = _Model()
        pool = FeaturePool(model.extract_features, self.SCHEDULE, 1 << 20)
        assert pool.images_needed(0) is None and pool.images_needed(3) is None
        first = _extract(torch.zeros(1, 3, 4, 6))
        assert pool.make(first, _item(self.SCHEDULE[0])[0], torch.device("cpu"))
        assert [pool.images_needed(k) for k in range(5)] == [(0, 1, 2), (0, 2), (0, 2), (0,), (0,)]
        assert pool.images_needed(5) is None and pool.images_needed(-1) is None

    def test_a_disabled_pool_needs_every_image(self):
        model = _Model()
        pool = FeaturePool(model.extract_features, self.SCHEDULE, 1)
        assert not pool.make(_extract(torch.zeros(1, 3, 4, 6)), _item(self.SCHEDULE[0])[0], torch.device("cpu"))
        assert pool.images_needed(1) is None

    def test_the_runner_checks_the_images_read(self, fake_cuda):
        from aramvs.pipeline._infer_graph import GraphedNetwork

        model = _Model()
        pool = FeaturePool(model.extract_features, self.SCHEDULE, 1 << 20)
        g = GraphedNetwork(model, "off", torch.device("cpu"), pool)
        g(*_item(self.SCHEDULE[0]), step=0)
        for m in pool.maps:  # the slots not yet written hold whatever the allocator gave (NaNs too)
            m.nan_to_num_(0.0)
        images = _item(self.SCHEDULE[1])
        assert pool.images_needed(1) == (0, 2)
        lean = images[0][:, [0, 2]].clone()  # view 1: held by the pool, not read
        g(lean, *images[1:], step=1, images_read=(0, 2))
        assert all(not torch.isnan(m).any() for m in pool.maps)
        with pytest.raises(RuntimeError, match=r"reads images \[0, 2\], only \[0\] were read"):
            g(*_item(self.SCHEDULE[2]), step=2, images_read=(0,))
        g.close()

    def test_an_item_read_in_part_never_reaches_the_whole_network(self, fake_cuda):
        from aramvs.pipeline._infer_graph import GraphedNetwork

        model = _Model()
        pool = FeaturePool(model.extract_features, self.SCHEDULE, 1 << 20)
        g = GraphedNetwork(model, "off", torch.device("cpu"), pool)
        g(*_item(self.SCHEDULE[0]), step=0)
        with pytest.raises(RuntimeError, match="reached the whole network"):
            g(*_item(self.SCHEDULE[1], size=(8, 6)), step=1, images_read=(0, 2))  # another size: no pool
        g.close()

    def test_load_item_reads_and_stacks_only_those(self, scene, model_and_item):
        from aramvs.pipeline._infer_read import load_item, open_scene
        from aramvs.pipeline.infer import InferConfig

        model, _ = model_and_item
        ds = open_scene(scene, scene.parent / "unused_out", InferConfig(num_src=2))
        full = load_item(ds, 1, False, model)
        reads = []
        real = ds.image_reader

        def counting(path):
            reads.append(path.name)
            return real(path)

        ds.image_reader = counting
        lean = load_item(ds, 1, False, model, needed=lambda: (0, 2))
        paths = ds.image_paths(1)
        assert sorted(reads) == sorted([paths[0].name, paths[2].name])
        assert lean["images_read"] == (0, 2) and "images_read" not in full
        assert lean["images"].shape == (2,) + full["images"].shape[1:]  # only the two read
        for j, k in enumerate((0, 2)):
            assert torch.equal(lean["images"][j], full["images"][k])
            assert torch.equal(item_image(lean["images"], lean["images_read"], k), full["images"][k])
        with pytest.raises(ValueError, match=r"view 1 was not read \(only \[0, 2\]\)"):
            item_image(lean["images"], lean["images_read"], 1)
        assert item_views(lean) == item_views(full) == 3
        np.testing.assert_array_equal(lean["reference_image"], full["reference_image"])
        assert lean["camera_error"] == full["camera_error"]
        ds.image_reader = real
        assert "images_read" not in load_item(ds, 1, False, model, needed=lambda: None)

    def test_the_reader_asks_for_each_items_step(self, scene, model_and_item):
        from aramvs.pipeline._infer_read import open_scene, reader
        from aramvs.pipeline.infer import InferConfig

        model, _ = model_and_item
        ds = open_scene(scene, scene.parent / "unused_out", InferConfig(num_src=2))
        todo = [4, 1, 3, 0, 2, 5]
        pool = FeaturePool(model.extract_features, [ds.view_ids(i) for i in todo], 1 << 30)
        asked = []

        def needed(step):
            asked.append(step)
            return (0,) if step % 2 else None

        r = reader(ds, todo, False, 2, model, needed=needed)
        got = [(i, item.get("images_read")) for i, item in r]
        r.close()
        assert [i for i, _ in got] == todo and sorted(asked) == list(range(6))
        assert [read for _, read in got] == [None, (0,), None, (0,), None, (0,)]
        assert pool.images_needed(0) is None  # not made: the reader would read every image


class TestPoolPlan:
    """The pool planned before the first view (FeaturePool.plan), so that the reading threads
    stack only what each pass reads from the first items on; make() keeps the plan or plans
    again, and the loop reads again an item that a stale plan left short (reads_enough)."""

    SCHEDULE = TestImagesNeeded.SCHEDULE
    PER_IMAGE = 600  # _extract's maps of a 4 x 6 image in float32
    FIVE = [(0, 1, 2), (0, 2), (0, 2), (0,), (0,)]  # five slots: every view held once computed
    FOUR = [(0, 1, 2), (0, 2), (0, 2), (0,), (0, 2)]  # four: view 1 evicted at item 2, so computed again at 4

    def _needed(self, pool):
        return [pool.images_needed(k) for k in range(len(self.SCHEDULE))]

    def _make(self, pool):
        return pool.make(_extract(torch.zeros(1, 3, 4, 6)), _item(self.SCHEDULE[0])[0], torch.device("cpu"))

    def test_the_plan_is_the_made_pools(self):
        pool = FeaturePool(_extract, self.SCHEDULE, 1 << 20)
        assert pool.plan((3, 4, 6), self.PER_IMAGE, 3)
        assert self._needed(pool) == self.FIVE and pool.maps is None
        policy = pool.slots
        assert self._make(pool) and not pool.replanned
        assert pool.slots is policy and self._needed(pool) == self.FIVE and pool.slots.slots == 5

    def test_other_slots_plan_again(self):
        pool = FeaturePool(_extract, self.SCHEDULE, 4 * self.PER_IMAGE + 10)
        assert pool.plan((3, 4, 6), self.PER_IMAGE // 4, 3)  # maps predicted too small: five slots
        assert self._needed(pool) == self.FIVE
        assert self._make(pool) and pool.replanned and pool.slots.slots == 4
        assert self._needed(pool) == self.FOUR
        shape = (3, 3, 4, 6)
        assert not pool.reads_enough(4, shape, (0,))  # read by the plan: view 1 (position 2) missing now
        assert pool.reads_enough(4, shape, (0, 2)) and pool.reads_enough(4, shape, None)
        assert pool.reads_enough(3, shape, (0,))
        assert not pool.reads_enough(1, (3, 3, 8, 6), (0, 2))  # another size: the whole network reads all

    def test_a_plan_on_other_images_is_made_again(self):
        pool = FeaturePool(_extract, self.SCHEDULE, 1 << 20)
        assert pool.plan((3, 8, 6), self.PER_IMAGE, 3)
        assert self._make(pool) and pool.replanned and self._needed(pool) == self.FIVE

    def test_no_plan_where_the_budget_holds_one_item(self):
        pool = FeaturePool(_extract, self.SCHEDULE, 3 * self.PER_IMAGE)
        assert not pool.plan((3, 4, 6), self.PER_IMAGE, 3)
        assert pool.images_needed(0) is None and pool.slots is None
        assert not FeaturePool(_extract, [[0, 1, 2]], 1 << 20).plan((3, 4, 6), self.PER_IMAGE, 3)  # nothing reused
        assert not FeaturePool(_extract, self.SCHEDULE, 1 << 20).plan((3, 4, 6), 0, 3)

    def test_a_disabled_pool_voids_the_plan(self):
        pool = FeaturePool(_extract, self.SCHEDULE, 2 * self.PER_IMAGE)
        assert pool.plan((3, 4, 6), self.PER_IMAGE // 4, 3)
        assert not self._make(pool) and pool.disabled is not None
        assert pool.images_needed(1) is None and pool.slots is None
        assert not pool.reads_enough(1, (3, 3, 4, 6), (0, 2)) and pool.reads_enough(1, (3, 3, 4, 6), None)

    def test_the_models_feature_shapes(self, model_and_item):
        model, _ = model_and_item
        with torch.no_grad():
            maps = model.extract_features(torch.rand(1, 3, 128, 192))
        assert [tuple(m.shape[1:]) for m in maps] == model.feature_shapes(128, 192)


@pytest.mark.filterwarnings("ignore:infer. the network's CUDA graph could not be captured")
class TestPlannedReadsInInfer:
    """infer_scene plans the pool before the first view: the items read ahead stack only what
    their passes read, and where the pool, once made, has other slots the loop reads the items
    left short again (the runner's eager pass from the pool stands in for the graphs)."""

    def _run(self, scene, model, out, monkeypatch, shrink: int):
        import aramvs.pipeline.infer as infer_mod
        from aramvs.pipeline._infer_graph import GraphedNetwork
        from aramvs.pipeline.infer import InferConfig, infer_scene

        fake_cuda_graphs(monkeypatch)
        per_image = sum(c * h * w for c, h, w in model.feature_shapes(128, 192)) * 4
        monkeypatch.setattr(infer_mod, "_uses_graphs", lambda *a: True)
        monkeypatch.setattr(infer_mod, "_feature_budget", lambda *a: 4 * per_image + 100)  # four of six views
        real_shapes = model.feature_shapes
        monkeypatch.setattr(model, "feature_shapes", lambda H, W: [(c // shrink, h, w) for c, h, w in real_shapes(H, W)],
                            raising=False)
        runners, reads, lean = [], [], []

        class AfterTheReads(GraphedNetwork):
            def __call__(self, *args, **kwargs):
                # the first pass after every item was read (all six at once): all by the plan
                deadline = time.monotonic() + 60
                while len(lean) < 6 and time.monotonic() < deadline:
                    time.sleep(0.005)
                return super().__call__(*args, **kwargs)

        def graphed(m, config, device, on_view, pool):
            g = AfterTheReads(m, config.amp, device, pool)
            g.failure = "stood in: eager from the pool"
            runners.append(g)
            return g

        real_load = infer_mod.load_item

        def load_again(*a, **k):
            reads.append(a[1])
            return real_load(*a, **k)

        monkeypatch.setattr(infer_mod, "_graphed", graphed)
        monkeypatch.setattr(infer_mod, "load_item", load_again)
        import aramvs.pipeline._infer_read as read_mod

        real_item = read_mod.load_item

        def counting(ds, index, pin, model=None, needed=None):
            item = real_item(ds, index, pin, model, needed)
            lean.append(item.get("images_read"))
            return item

        monkeypatch.setattr(read_mod, "load_item", counting)
        infer_scene(scene, model, out, InferConfig(num_src=2, io_threads=6), progress=False)
        monkeypatch.undo()
        return runners[0].pool, reads, lean

    def test_a_right_plan_reads_lean_from_the_first_items(self, scene, model_and_item, tmp_path, monkeypatch):
        from _pipelinefixtures import output_files
        from aramvs.pipeline.infer import InferConfig, infer_scene

        model, _ = model_and_item
        pool, again, lean = self._run(scene, model, tmp_path / "planned", monkeypatch, shrink=1)
        assert not pool.replanned and again == []
        assert len(lean) == 6 and None not in lean and (0, 1, 2) in lean  # every item read by the plan
        assert any(len(r) < 3 for r in lean)  # stacked in part
        infer_scene(scene, model, tmp_path / "plain", InferConfig(num_src=2, feature_cache_mib=0), progress=False)
        a, b = output_files(tmp_path / "plain"), output_files(tmp_path / "planned")
        assert a.keys() == b.keys() and all(a[k] == b[k] for k in a if k.endswith(".pfm"))

    def test_a_stale_plan_reads_again(self, scene, model_and_item, tmp_path, monkeypatch):
        from _pipelinefixtures import output_files
        from aramvs.pipeline.infer import InferConfig, infer_scene

        model, _ = model_and_item
        pool, again, _ = self._run(scene, model, tmp_path / "stale", monkeypatch, shrink=8)  # predicted too small
        assert pool.replanned and pool.slots.slots == 4 and again  # some items read again, whole
        infer_scene(scene, model, tmp_path / "plain", InferConfig(num_src=2, feature_cache_mib=0), progress=False)
        a, b = output_files(tmp_path / "plain"), output_files(tmp_path / "stale")
        assert a.keys() == b.keys() and all(a[k] == b[k] for k in a if k.endswith(".pfm"))
