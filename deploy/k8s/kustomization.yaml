# kubectl apply -k deploy/k8s   (after deploy/k8s/create-secrets.sh; deploy/README.md)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: visc
resources:
  - namespace.yaml
  - config.yaml
  - router.yaml
  - ingest.yaml
  - model-server.yaml
  - labeler.yaml
  - trainer.yaml
images:
  - name: visc-fleet
    newName: registry.example.com/visc-fleet
    newTag: 0.1.0
