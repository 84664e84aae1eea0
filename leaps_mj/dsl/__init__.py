"""The DSL: vocabulary, syntax trees, parsers, printer, interpreter, simplifier, sampler."""
