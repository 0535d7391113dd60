"""The vectorised decoder must give exactly what rosbags gives, message by message, whatever the layouts."""

import numpy as np

from fan_ros.bagio.fastdecode import BatchDecoder
from fan_ros.bagio.typestore import fan_typestore

STATE = "sensor_msgs/msg/JointState"


def joint_state(store, names, position, velocity=(), sec=0, frame=""):
    T = store.types
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=7), frame_id=frame)
    return store.serialize_cdr(
        T[STATE](header=header, name=list(names), position=np.asarray(position, float),
                 velocity=np.asarray(velocity, float), effort=np.zeros(0)), STATE,
    )


def reference(store, datas):
    return [store.deserialize_cdr(d, STATE) for d in datas]


def flatten(groups, n, field="position"):
    """Per message index: (names, array) from the decoder's groups; every index exactly once."""
    out = [None] * n
    for g in groups:
        for row, i in enumerate(g.indices):
            assert out[i] is None, f"message {i} decoded twice"
            out[i] = (list(g.msg.name), g.arrays[field][row])
    assert all(o is not None for o in out)
    return out


def test_mixed_layouts_decode_exactly_like_rosbags():
    store = fan_typestore()
    rng = np.random.default_rng(0)
    names = [f"j{i}" for i in range(7)]
    datas = []
    for i in range(300):
        kind = i % 5
        if kind == 0:
            datas.append(joint_state(store, names, rng.normal(size=7), sec=i))
        elif kind == 1:  # names in another order
            datas.append(joint_state(store, names[::-1], rng.normal(size=7), sec=i))
        elif kind == 2:  # velocity present: a different length, position offset unchanged
            datas.append(joint_state(store, names, rng.normal(size=7), rng.normal(size=7), sec=i))
        elif kind == 3:  # another frame id: position shifts
            datas.append(joint_state(store, names, rng.normal(size=7), sec=i, frame="base_link_" + "x" * (i % 3)))
        else:  # a fresh random permutation of names every time: many layouts, beyond the cap
            datas.append(joint_state(store, list(rng.permutation(names)), rng.normal(size=7), sec=i))
    decoder = BatchDecoder(store, STATE, ("position", "velocity"))
    got = flatten(decoder.decode(datas), len(datas))
    for i, (msg, (names_got, position)) in enumerate(zip(reference(store, datas), got)):
        assert names_got == list(msg.name), i
        np.testing.assert_array_equal(position, msg.position)
    assert decoder.fast > 150 and decoder.slow > 0  # both paths were exercised


def test_junk_in_alignment_padding_is_ignored_and_other_differences_are_not():
    store = fan_typestore()
    good = joint_state(store, ["a", "b"], [1.0, 2.0], frame="f")  # 'f\\0' then padding before the names count
    header_end = 4 + 8 + 4 + 2  # encapsulation, stamp, frame_id length, 'f\\0'
    assert good[header_end] == 0
    padded = []
    for i in range(8):  # rmw_fastrtps leaves whatever was in its buffer in the padding
        raw = bytearray(joint_state(store, ["a", "b"], [1.0 + i, 2.0], frame="f"))
        raw[header_end] = 0xAB + i
        padded.append(bytes(raw) + bytes([i + 1]) * 4)  # and trailing bytes after the last field
    decoder = BatchDecoder(store, STATE, ("position",))
    got = flatten(decoder.decode(padded), 8)
    # one layout for all 8 (more than MAX_LAYOUTS_PER_LENGTH): the junk is "don't care", not part of a layout
    assert decoder.fast == 8 and decoder.slow == 0
    for i, (names, position) in enumerate(got):
        assert names == ["a", "b"]
        np.testing.assert_array_equal(position, [1.0 + i, 2.0])
    # a byte that does carry a value (here the frame id's character) is never ignored
    other = bytearray(padded[0])
    other[16] = ord("g")
    groups = decoder.decode([bytes(other)])
    assert groups[0].msg.header.frame_id == "g"


def test_big_endian_messages_decode_correctly():
    store = fan_typestore()
    T = store.types
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="")
    msgs = [T[STATE](header=header, name=["a", "b", "c"], position=np.array([i, -i, 0.5 * i]),
                     velocity=np.zeros(0), effort=np.zeros(0)) for i in range(10)]
    datas = [bytes(store.serialize_cdr(m, STATE, little_endian=False)) for m in msgs]
    assert datas[0][1] == 0  # big-endian encapsulation
    decoder = BatchDecoder(store, STATE, ("position",))
    got = flatten(decoder.decode(datas), len(datas))
    for m, (_, position) in zip(msgs, got):
        np.testing.assert_array_equal(position, m.position)
    assert decoder.fast == len(datas) and decoder.slow == 0  # a big-endian layout is learned, not left to rosbags


def test_every_message_is_decoded_once_by_one_of_the_two_paths():
    """Past MAX_LAYOUTS_PER_LENGTH layouts of one length, the rest go to rosbags one by one: the counters say
    exactly how many went each way."""
    store = fan_typestore()
    rng = np.random.default_rng(4)
    names = [f"j{i}" for i in range(7)]
    datas = [joint_state(store, names, rng.normal(size=7), sec=i) for i in range(20)]  # one layout: all fast
    datas += [joint_state(store, list(rng.permutation(names)), rng.normal(size=7), sec=i) for i in range(30)]
    decoder = BatchDecoder(store, STATE, ("position",))
    got = flatten(decoder.decode(datas), len(datas))
    assert decoder.fast + decoder.slow == len(datas) and decoder.fast >= 20 and decoder.slow >= 20
    for msg, (names_got, position) in zip(reference(store, datas), got):
        assert names_got == list(msg.name)
        np.testing.assert_array_equal(position, msg.position)


def test_decode_buffer_reads_messages_wherever_they_lie_in_the_buffer():
    """Messages of one length back to back (stride == length), at a constant stride with gaps (the strided view),
    and at irregular offsets (the gathered copy), mixed with messages of another length: the same rows as
    rosbags gives for each message on its own, as float64."""
    store = fan_typestore()
    rng = np.random.default_rng(9)
    names = [f"j{i}" for i in range(7)]
    for placement in ("back to back", "constant gaps", "irregular"):
        datas = [joint_state(store, names, rng.normal(size=7), sec=i) for i in range(12)]
        datas += [joint_state(store, names, rng.normal(size=7), rng.normal(size=7), sec=i) for i in range(5)]
        order = rng.permutation(len(datas)) if placement == "irregular" else np.arange(len(datas))
        buffer, starts, lengths = bytearray(), np.zeros(len(datas), np.int64), np.zeros(len(datas), np.int64)
        for k in order:
            gap = {"back to back": 0, "constant gaps": 13, "irregular": int(rng.integers(0, 40))}[placement]
            buffer += bytes(rng.integers(0, 256, gap).astype(np.uint8))
            starts[k], lengths[k] = len(buffer), len(datas[k])
            buffer += datas[k]
        array = np.frombuffer(bytes(buffer), np.uint8)
        groups = BatchDecoder(store, STATE, ("position", "velocity")).decode_buffer(array, starts, lengths)
        got = flatten(groups, len(datas))
        velocities = flatten(groups, len(datas), "velocity")
        for i, msg in enumerate(reference(store, datas)):
            np.testing.assert_array_equal(got[i][1], msg.position, err_msg=f"{placement}: message {i}")
            np.testing.assert_array_equal(velocities[i][1], msg.velocity, err_msg=f"{placement}: message {i}")
        assert all(a.dtype == np.float64 for g in groups for a in g.arrays.values())
