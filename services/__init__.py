"""The services of the attention loop (source, attention, detector, parser) and their runtime.

`services.handlers` holds the services' logic as plain classes (typed schema
messages in, messages to publish out, no Zenoh); the in-process evaluator
(`stare.evaluate`) runs them directly and the Zenoh service shells built on
`services.runtime` wrap them.
"""
