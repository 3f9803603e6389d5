"""simkit"""
