"""Type hashes against the values ROS 2's own generated JSON publishes (share/<pkg>/<kind>/<Type>.json of the
Jazzy packages), and the shipped footstep_msgs hash file against the shipped definitions."""
import json

import pytest

from services.ros2 import types
from services.ros2.gateway import GatewayConfig, Translator

# from the message packages' generated JSON (ros-jazzy-* 2025-10/11 wheels) and rmw_zenoh's design document
GOLDEN = {
    "geometry_msgs/msg/PoseStamped": "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "nav_msgs/msg/Path": "RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b",
    "sensor_msgs/msg/PointCloud2": "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5",
    "visualization_msgs/msg/MarkerArray": "RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf",
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "action_msgs/msg/GoalStatusArray": "RIHS01_6c1684b00f177d37438febe6e709fc4e2b0d4248dca4854946f9ed8b30cda83e",
    "action_msgs/srv/CancelGoal": "RIHS01_573d8b0a534451d7bc2ac8c5ffde8ac14b8593b7001175d0cd6516dcbeb8689a",
    "service_msgs/msg/ServiceEventInfo": "RIHS01_41bcbbe07a75c9b52bc96bfd5c24d7f0fc0a08c0cb7921b3373c5732345a6f45",
    # /tf and /tf_static; pyzeros' ros2_pyterfaces (hash_rihs01 over its own schema) gives the same two values
    "tf2_msgs/msg/TFMessage": "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    "geometry_msgs/msg/TransformStamped": "RIHS01_0a241f87d04668d94099cbb5ba11691d5ad32c2f29682e4eb5653424bd275206",
}
# test_msgs/action/Fibonacci.json: every part rosidl derives from an action
FIBONACCI = {
    "": "RIHS01_be9273e3557225044b4a040811112491f7079326e3a573f83258b0b4c30bd069",
    "_Goal": "RIHS01_e58ef5a8f4f039ab522a740823547c460b1d5aed8031c8b7825d33d345d90df8",
    "_Result": "RIHS01_0774b095467813c6904d475498b5486b7ebd4cda6a4569f97e8de8c862689049",
    "_Feedback": "RIHS01_7d1110f2efa019ad5ad8ad2244db98d862f39dc9fae8c976814b0065fa2f32d5",
    "_FeedbackMessage": "RIHS01_37487bae8cea358366b97003c1ef1ca7ce7c08df36f9e8cca496624226aee64e",
    "_SendGoal": "RIHS01_d807633803e38e164276573cd97e9fbd71e109c290bbf4cc312a0a1c9da7bbd9",
    "_SendGoal_Request": "RIHS01_dfe75c73dc2c090cbc8fd8c45039bfa279d16aa6aadd348f812c6adad26e669e",
    "_SendGoal_Response": "RIHS01_1e7e84f7edf1fb020d9e51c7842bceef4cbdbd847f354125f3227cf4f314a683",
    "_SendGoal_Event": "RIHS01_a20e708c6aae7a99d1eb0e930a0916f596bb5bae93a342a61752e13135be2c44",
    "_GetResult": "RIHS01_5d30fdeb21d20e117aa5f36c7b4f0b6874f1a8cf7a9c038d58f1156c5737b209",
    "_GetResult_Request": "RIHS01_c65e93c4c4328d7f1abd6ace83dba8e5fa0f32de76b4d2c96b5c655d94803b92",
    "_GetResult_Response": "RIHS01_ef88159d47a3d21d9bf4bec690cf668939d9542db28a9cfd77dbcd97eaf1add2",
    "_GetResult_Event": "RIHS01_fe0aa5843ef10550a9b322aeeccd5b11e78bca05b3571cf6999c51bff30c1e23",
}

# nav2_msgs/action/NavigateToPose (Jazzy and Kilted fields), by rosidl_generator_type_description 4.6.6 (Jazzy
# wheels) over services/ros2/nav2_msgs/action/NavigateToPose.action (scripts/ros2_rosidl_hashes.py)
NAVIGATE = {
    "": "RIHS01_a56dba8a3234a1215e610180dc703ae25bbf406dded8b54887891c9732857eab",
    "_SendGoal": "RIHS01_a4fcb3bee1bf32e21a0e541a943b221aa0826996e2c98f079b47022b256f48b5",
    "_GetResult": "RIHS01_c407920357d566771e8882b4ef4d1f1a84ee922d609920ccd57faa6d6e391dc5",
    "_FeedbackMessage": "RIHS01_9d1f6fa2eb975ce733b419ac2e97b134d8ff92b6478b6559feed9a50bdfd82b3",
}


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_standard_and_cancel_hashes_match_ros(name):
    assert types.type_hash(name) == GOLDEN[name]


def test_an_action_is_hashed_as_rosidl_does():
    ts = types.typestore()
    ts.register({k: v for k, v in types.action_definitions(
        "test_msgs/action/Fibonacci", "int32 order", "int32[] sequence", "int32[] sequence").items()
        if k not in ts.fielddefs})
    got = {suffix: ts.hash_rihs01(f"test_msgs/action/Fibonacci{suffix}") for suffix in FIBONACCI}
    assert got == FIBONACCI


def test_services_hash_like_the_design_documents_add_two_ints():
    ts = types.typestore()
    defs = types.service_definitions("example_interfaces/srv/AddTwoInts", "int64 a\nint64 b", "int64 sum")
    ts.register({k: v for k, v in defs.items() if k not in ts.fielddefs})
    assert ts.hash_rihs01("example_interfaces/srv/AddTwoInts") == \
        "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"


def test_shipped_hash_file_is_current():
    """Editing a .msg/.action without regenerating (python -m services.ros2.types) fails here."""
    shipped = json.loads(types.HASH_FILE.read_text())["type_hashes"]
    assert shipped == types.footstep_hashes()
    assert set(shipped) >= {types.ACTION, f"{types.ACTION}_SendGoal", f"{types.ACTION}_GetResult",
                            f"{types.ACTION}_FeedbackMessage", "footstep_msgs/msg/Footstep"}


@pytest.mark.parametrize("distro", ["jazzy", "kilted"])
def test_navigate_to_pose_hashes_as_rosidl_does(distro):
    got = {suffix: types.type_hash(f"{types.NAVIGATE}{suffix}", distro) for suffix in NAVIGATE}
    assert got == NAVIGATE
    fields = [name for name, _ in types.typestore(distro).fielddefs[f"{types.NAVIGATE}_Result"][1]]
    assert fields == ["error_code", "error_msg"]


def test_shipped_navigate_hash_file_is_current():
    shipped = json.loads(types.NAV2_HASH_FILE.read_text())["type_hashes"]
    assert shipped == types.navigate_hashes()
    assert {f"{types.NAVIGATE}{s}" for s in NAVIGATE} <= set(shipped)


def test_humble_writes_the_placeholder():
    assert types.type_hash(types.POSE, "humble") == "TypeHashNotSupported"
    ts = types.typestore("humble")  # Humble's own definitions; no service Event types (it has no service_msgs)
    assert f"{types.ACTION}_SendGoal_Request" in ts.fielddefs and f"{types.ACTION}_SendGoal_Event" not in ts.fielddefs
    assert [n for n, _ in ts.fielddefs[f"{types.NAVIGATE}_Result"][1]] == ["result"]  # Humble's std_msgs/Empty
    Translator(GatewayConfig(distro="humble")).warm_up()  # every message the gateway writes serialises
    with pytest.raises(ValueError, match="distro"):
        types.typestore("rolling-ish")


def test_cdr_has_the_little_endian_header():
    ts = types.typestore()
    msg = ts.types[types.STRING](data="hi")
    raw = ts.serialize_cdr(msg, types.STRING)
    assert raw[:4] == b"\x00\x01\x00\x00"
    assert ts.deserialize_cdr(raw, types.STRING).data == "hi"
