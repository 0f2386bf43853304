"""Tests of the deployment files: Dockerfile, docker-compose, router configs."""
