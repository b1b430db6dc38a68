"""Keys, tokens, QoS fields, GIDs and attachments against rmw_zenoh's design document and its parsing rules."""
import struct

import pytest
import xxhash

from services.ros2 import wire

STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
ADD_HASH = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"


def test_data_keys_of_the_design_document():
    assert wire.data_key(0, "/chatter", "std_msgs/msg/String", STRING_HASH) == \
        f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    assert wire.data_key(0, wire.qualified_name("/robot1", "chatter"), "std_msgs/msg/String", STRING_HASH) == \
        f"0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    assert wire.data_key(2, "/add_two_ints", "example_interfaces/srv/AddTwoInts", ADD_HASH) == \
        f"2/add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/{ADD_HASH}"


def test_action_part_types():
    assert wire.dds_type("footstep_msgs/action/PlanFootsteps_SendGoal") == \
        "footstep_msgs::action::dds_::PlanFootsteps_SendGoal_"
    assert wire.ros_type("geometry_msgs::msg::dds_::PoseStamped_") == "geometry_msgs/msg/PoseStamped"


def test_qualified_names():
    assert wire.qualified_name("/", "goal_pose") == "/goal_pose"
    assert wire.qualified_name("/humanoid", "goal_pose") == "/humanoid/goal_pose"
    assert wire.qualified_name("/humanoid", "/points") == "/points"
    assert wire.qualified_name("/humanoid", "plan_footsteps/_action/send_goal") == \
        "/humanoid/plan_footsteps/_action/send_goal"


def test_tokens_of_the_design_document():
    listener = wire.NodeInfo(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "/", "listener")
    assert wire.node_token(listener) == "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    assert wire.endpoint_token(listener, 10, "MS", "/chatter", "std_msgs/msg/String", STRING_HASH,
                               wire.QoS(depth=10)) == \
        ("@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/"
         f"{STRING_HASH}/::,10:,:,:,,")
    talker = wire.NodeInfo(2, "8b20917502ee955ac4476e0266340d5c", 0, "/", "talker")
    assert wire.endpoint_token(talker, 10, "MP", "/chatter", "std_msgs/msg/String", STRING_HASH,
                               wire.QoS(depth=7)).endswith("/talker/%chatter/std_msgs::msg::dds_::String_/"
                                                           f"{STRING_HASH}/::,7:,:,:,,")
    server = wire.NodeInfo(2, "f9980ee0495eaafb3e38f0d19e2eae12", 0, "/", "add_two_ints_server")
    assert wire.endpoint_token(server, 10, "SS", "/add_two_ints", "example_interfaces/srv/AddTwoInts", ADD_HASH,
                               wire.QoS(depth=10)) == \
        ("@ros2_lv/2/f9980ee0495eaafb3e38f0d19e2eae12/0/10/SS/%/%/add_two_ints_server/%add_two_ints/"
         f"example_interfaces::srv::dds_::AddTwoInts_/{ADD_HASH}/::,10:,:,:,,")


def test_namespaced_tokens_mangle_slashes():
    node = wire.NodeInfo(0, "ab", 0, "/humanoid/left", "footstep")
    tok = wire.endpoint_token(node, 3, "MP", "/humanoid/left/footstep_plan", "nav_msgs/msg/Path", "RIHS01_x",
                              wire.QOS_DEFAULT)
    chunks = tok.split("/")
    assert chunks[7] == "%humanoid%left" and chunks[9] == "%humanoid%left%footstep_plan"
    assert wire.parse_token(tok).namespace == "/humanoid/left"


@pytest.mark.parametrize("qos, text", [
    (wire.QoS(depth=10), "::,10:,:,:,,"),
    (wire.QOS_SENSOR, "2::,5:,:,:,,"),
    (wire.QOS_LATCHED, ":1:,1:,:,:,,"),
    (wire.QoS(), "::,:,:,:,,"),
])
def test_qos_field_round_trips(qos, text):
    assert qos.to_field() == text
    assert wire.QoS.parse(text) == qos


@pytest.mark.parametrize("bad", ["::,10:,:,:", "3::,10:,:,:,,", "x::,10:,:,:,,", "::10:,:,:,,", "::,10:,:,:,"])
def test_bad_qos_fields_are_refused(bad):
    with pytest.raises(wire.WireError):
        wire.QoS.parse(bad)


def test_token_parsing_follows_rmw_zenohs_rules():
    node = wire.NodeInfo(0, "z1", 0, "/", "footstep")
    good = wire.endpoint_token(node, 1, "MS", "/goal_pose", "geometry_msgs/msg/PoseStamped", "RIHS01_y",
                               wire.QOS_DEFAULT)
    t = wire.parse_token(good)
    assert (t.kind, t.name, t.type_name, t.qos) == ("MS", "/goal_pose", "geometry_msgs::msg::dds_::PoseStamped_",
                                                    wire.QOS_DEFAULT)
    assert len(good.split("/")) == 13
    assert len(wire.node_token(node).split("/")) == 9
    for broken in (good.rsplit("/", 1)[0], good.replace("/MS/", "//"), good.replace("::,10:,:,:,,", "oops"),
                   wire.node_token(node) + "/extra", good.replace("@ros2_lv", "@ros2")):
        with pytest.raises(wire.WireError):
            wire.parse_token(broken)


def test_gid_is_xxh3_128_of_the_token_low_half_first():
    tok = "@ros2_lv/0/z1/0/1/MP/%/%/footstep/%footstep_plan/nav_msgs::msg::dds_::Path_/RIHS01_x/::,10:,:,:,,"
    g = wire.gid(tok)
    h = xxhash.xxh3_128_intdigest(tok.encode())
    assert len(g) == 16
    assert struct.unpack("<QQ", g) == (h & (2**64 - 1), h >> 64)


def test_attachment_layout_and_sequence():
    seqr = wire.Sequencer(bytes(range(16)))
    a1, a2 = wire.Attachment.parse(seqr.next()), wire.Attachment.parse(seqr.next())
    raw = seqr.next()
    assert len(raw) == 33 and raw[16] == 0x10 and raw[17:] == bytes(range(16))
    assert (a1.sequence, a2.sequence, struct.unpack_from("<q", raw)[0]) == (1, 2, 3)
    assert a2.timestamp_ns >= a1.timestamp_ns > 1_600_000_000 * 10**9
    with pytest.raises(wire.WireError):
        wire.Attachment.parse(None)
    with pytest.raises(wire.WireError):
        wire.Attachment.parse(raw[:32])
    with pytest.raises(wire.WireError):
        wire.Attachment.parse(raw[:16] + b"\x08" + raw[17:])
