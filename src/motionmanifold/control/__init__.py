"""Synthesis and control (the paper's Algorithm 1): a streaming controller that steps DYN one frame
at a time for one or many characters, under default or target control."""
