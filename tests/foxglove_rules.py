"""The rules of Foxglove's and Lichtblick's JSON Schema parser, written out for the tests:
``parseJsonSchema`` in ``packages/mcap-support/src/parseJsonSchema.ts`` (the same in
foxglove/studio at 9abf665 and lichtblick-suite/lichtblick at 3845f41), which turns a
channel's schema into the datatypes its panels read ("Failed to parse channel schema" when
it throws); and a protobuf channel decoded as they decode it, with the message class built
from the FileDescriptorSet of the channel's schema alone."""


def foxglove_schema_problems(schema: dict, where: str = "root") -> list[str]:
    """Foxglove's (and Lichtblick's) ``parseJsonSchema`` rules, which turn a channel's JSON
    Schema into datatypes: every object typed "object" with a properties map, every property
    one type string, an array's items one primitive or an object (never an array), oneOf only
    of numeric constants. The problems found (none: the panel can read the channel)."""
    out = []
    if schema.get("type") != "object" or not isinstance(schema.get("properties"), dict):
        return [f"{where}: an object needs type object and a properties map"]
    for name, prop in schema["properties"].items():
        at = f"{where}.{name}"
        if "oneOf" in prop:
            if not all(isinstance(o.get("const"), (int, float)) for o in prop["oneOf"]):
                out.append(f"{at}: oneOf other than numeric constants")
            continue
        kind = prop.get("type")
        if not isinstance(kind, str):
            out.append(f"{at}: type {kind!r} is not one type string")
        elif kind == "object":
            out += foxglove_schema_problems(prop, at)
        elif kind == "array":
            items = prop.get("items")
            if not isinstance(items, dict) or items.get("type") not in (
                    "boolean", "number", "integer", "string", "object"):
                out.append(f"{at}: array items {items!r} are not a primitive or an object")
            elif items["type"] == "object":
                out += foxglove_schema_problems(items, f"{at}[]")
    return out


def protobuf_class(schema_name: str, data: bytes):
    """The message class Foxglove (and Lichtblick) decodes a protobuf channel with: built in
    a pool of its own from the channel schema's FileDescriptorSet alone (every file the
    message needs, none taken from elsewhere), the message named ``schema_name``."""
    from google.protobuf import descriptor_pb2, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(data)
    return message_factory.GetMessages(list(fds.file))[schema_name]


def recorded_protobuf(rec, message):
    """A protobuf message of a recording (``logs.reader.Recording``) decoded with the schema
    recorded for its channel."""
    schema = rec.schemas[rec.channels[message.channel_id].schema_id]
    assert schema.encoding == "protobuf" and message.encoding == "protobuf", schema.name
    return protobuf_class(schema.name, schema.data).FromString(message.data)
